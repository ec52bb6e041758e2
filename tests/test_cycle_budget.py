"""The cycle budget (flightctl/deadline.py): a solve that would run past its deadline ends as
SolveStatus.DEADLINE, a solve that fits is the uncapped solve bit for bit, and nominal
flights are unchanged by it.

Timing-independent: the deadlines here run on a fixed clock and the cost per outer
iteration is set, so that each solve's cap is known exactly; the flights compare a budgeted
controller with an unbudgeted one under a budget that no stall of a loaded machine reaches,
with the number of deadline failures checked to be zero rather than assumed.
"""

import numpy as np
import pytest

from flightctl import load_scenario, make_controller
from flightctl.deadline import COST_WINDOW, Deadline
from flightctl.model import hover_state
from flightctl.qp import SolveStatus
from sitl.closed_loop import fly

PER_OUTER_S = 1.0   # set cost of one outer iteration: the cap is (remaining / 1 s)


def set_cost(solver, per_outer_s):
    for _ in range(COST_WINDOW):
        solver.outer_cost.add(per_outer_s)


def fixed_deadline(outer_iterations: float) -> Deadline:
    """A deadline on a clock that stands still, room for exactly this many outer
    iterations at PER_OUTER_S (plus half of one)."""
    return Deadline((outer_iterations + 0.5) * PER_OUTER_S, lambda: 0.0)


@pytest.fixture(scope="module")
def flown():
    """An ST-MPC controller on the aperture after 1 s: its QP loaded, and a state off the
    prediction (so that the QP has work to do)."""
    sc = load_scenario("aperture")
    c = make_controller("st-mpc", sc)
    x = hover_state(sc.start)
    c.initialize(x, 0.0)
    t = 0.0
    for _ in range(50):
        c.feedback(x, t)
        c.prepare()
        x = c.prediction.x[1].copy()
        t += c.period_s
    x[3:6] += [0.3, -0.2, 0.1]
    return c, x


def solve_soft(c, x, deadline):
    """The prepared soft QP solved for x (its hard-first attempt cut at 1 outer iteration,
    which fails on this state, so the soft QP runs); the same prepared QP every call
    (cold duals, warm start at du = 0: deterministic)."""
    solver = c.rti.solver
    solver.hard.qp.settings.max_iter = 1
    try:
        dx0 = x - c.rti.prepared.x_bar[0]
        return solver.solve(dx0, deadline)
    finally:
        solver.hard.qp.settings.max_iter = 3


def test_a_solve_within_its_cap_is_the_uncapped_solve_and_one_past_it_fails(flown):
    c, x = flown
    solver = c.rti.solver
    free = solve_soft(c, x, None)
    outer = solver.qp.results.info.iter_ext
    assert free.status is SolveStatus.SOLVED and outer >= 3, outer   # soft, several outer
    set_cost(solver.hard, 1e-9)                                     # the hard try: no cap
    set_cost(solver, PER_OUTER_S)
    capped = solve_soft(c, x, fixed_deadline(outer))
    assert capped.status is SolveStatus.SOLVED
    np.testing.assert_array_equal(capped.du, free.du)               # bit for bit
    np.testing.assert_array_equal(capped.slack, free.slack)
    assert solver.qp.settings.max_iter == c.scenario.controller.qp.max_iter  # restored
    set_cost(solver, PER_OUTER_S)
    short = solve_soft(c, x, fixed_deadline(outer - 1))
    assert short.status is SolveStatus.DEADLINE
    assert solver.qp.results.info.iter_ext == outer - 1              # it ran up to its cap


def test_no_room_for_a_stage_fails_it_without_solving(flown):
    c, x = flown
    solver = c.rti.solver
    set_cost(solver.hard, PER_OUTER_S)
    before = solver.hard.qp.results.info.iter_ext
    sol = solver.solve(x - c.rti.prepared.x_bar[0], fixed_deadline(0.0))  # < one iteration
    assert sol.status is SolveStatus.DEADLINE and sol.iterations == 0
    assert np.all(sol.du == 0.0)
    assert solver.hard.qp.results.info.iter_ext == before            # the hard QP never ran
    set_cost(solver.hard, 1e-9)
    set_cost(solver, 1e-9)


def test_the_controller_reports_a_deadline_failure_and_flies_its_fallback(flown):
    c, x = flown
    set_cost(c.rti.solver.hard, PER_OUTER_S)
    u_guess = c.rti.prepared.u_bar[0].copy()      # the shifted previous solution
    failures = c.diagnostics.solver_failures
    u = c.feedback(x, 1.0, fixed_deadline(0.0))
    assert c.last_status is SolveStatus.DEADLINE
    assert c.diagnostics.solver_failures == failures + 1
    assert c.diagnostics.failure_statuses.get("deadline", 0) >= 1
    np.testing.assert_allclose(u, np.clip(u_guess, c.rti.u_min, c.rti.u_max))
    c.prepare()
    set_cost(c.rti.solver.hard, 1e-9)
    set_cost(c.rti.solver, 1e-9)


def test_an_initialisation_stops_at_its_deadline_after_its_first_iteration():
    sc = load_scenario("track-A")
    x = hover_state(sc.start)
    counts = []
    for deadline in (None, Deadline(0.0, lambda: 1.0)):                # past already
        c = make_controller("st-mpc", sc)
        calls = []
        prepare = c.rti.prepare
        c.rti.prepare = lambda *a, _p=prepare, _c=calls, **k: (_c.append(1), _p(*a, **k))[1]
        c.initialize(x, 0.0, max_iter=20, deadline=deadline)
        counts.append(len(calls))
        assert c.last_status is SolveStatus.SOLVED and c.initialized
        assert np.all(np.isfinite(c.prediction.u))
    assert counts[1] == 2 < counts[0]    # one Gauss-Newton iteration + the first QP


class Budgeted:
    """A controller whose every feedback gets a deadline `budget_s` after it starts."""

    def __init__(self, inner, budget_s):
        self._inner, self.budget_s = inner, budget_s

    def feedback(self, x, t):
        return self._inner.feedback(x, t, Deadline.after(self.budget_s))

    def __getattr__(self, name):
        return getattr(self._inner, name)


@pytest.mark.parametrize("scenario", ["track-A", "aperture"])
def test_nominal_flights_are_unchanged_by_the_budget(scenario):
    sc = load_scenario(scenario)
    # Two unbudgeted flights of two controllers in one process can differ in the last bit
    # (2e-14 m, found here before any budget: numpy's results depend on how the arrays are
    # aligned in memory), so the flights are compared to 1e-9, far below any figure.
    free = fly(sc, make_controller("st-mpc", sc))
    inner = make_controller("st-mpc", sc)
    # 5 s, not the service's 10 ms: at load 13 a 200 ms budget was once missed (the
    # process stalled); that a cap which binds but is met changes nothing is shown above
    budgeted = fly(sc, Budgeted(inner, 5.0))
    assert inner.diagnostics.failure_statuses.get("deadline", 0) == 0
    assert budgeted.success == free.success and free.success
    np.testing.assert_allclose(budgeted.x, free.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(budgeted.u, free.u, rtol=0, atol=1e-9)
    assert budgeted.rmse_to_reference_m == pytest.approx(free.rmse_to_reference_m, abs=1e-9)


def test_an_expensive_cut_solve_caps_the_next_solves_until_one_costs_its_usual():
    """One solve cut at its cap with 10x the usual cost per outer iteration: the next
    solves' caps count with that cost (such a QP overruns once, not every cycle) until a
    solve's iterations cost their usual again; then the measured quantile again."""
    from flightctl.deadline import WorkCost
    cost = WorkCost()
    for _ in range(COST_WINDOW):
        cost.add(1e-4)
    assert cost.predicted_s() == pytest.approx(1e-4)       # measured, no factor on top
    room = Deadline(4.05e-3, lambda: 0.0)                    # 4 ms left
    assert cost.steps_within(room, 50) == 40
    cost.add_cut(1e-3)
    assert cost.steps_within(room, 50) == 4                # not 40
    cost.add_cut(9e-4)                                     # still expensive: still capped
    assert cost.steps_within(room, 50) == 4
    cost.add(1e-4)                                         # back to its usual cost
    assert cost.steps_within(room, 50) == 40


def test_a_cut_at_the_usual_cost_leaves_the_cap_alone():
    """A solve cut only because the time was short (its iterations cost what they always
    do) says nothing about the next QP."""
    from flightctl.deadline import WorkCost
    cost = WorkCost()
    for _ in range(COST_WINDOW):
        cost.add(1e-4)
    cost.add_cut(1.5e-4)
    assert cost.steps_within(Deadline(4.05e-3, lambda: 0.0), 50) == 40


def test_the_cap_counts_with_the_slower_tenth_of_the_measured_costs():
    """The predicted cost of an outer iteration is the 0.9 quantile of the window: six
    slow solves in 64 (under 10 %) leave the cap alone, seven set it by their cost."""
    from flightctl.deadline import ITERATION_QUANTILE, WorkCost
    assert ITERATION_QUANTILE == 0.9
    cost = WorkCost()
    for _ in range(COST_WINDOW - 6):
        cost.add(1e-4)
    for _ in range(6):
        cost.add(2e-4)                                     # 2x: not "expensive"
    room = Deadline(4.05e-3, lambda: 0.0)
    assert cost.steps_within(room, 50) == 40
    cost.add(2e-4)                                         # 7 of 64 now: rank 57 of 0..63
    assert cost.steps_within(room, 50) == 20


def test_the_memory_of_an_expensive_solve_ends_even_if_no_solve_can_start():
    """Refused attempts count: with the cap at 0 no solve runs and none is measured, and
    the memory must still end (it once held every solve off until the vehicle fell)."""
    from flightctl.deadline import WorkCost
    cost = WorkCost()
    for _ in range(COST_WINDOW):
        cost.add(1e-4)
    cost.add_cut(2e-2)                                     # 200x: nothing fits in 4 ms
    room = Deadline(4.05e-3, lambda: 0.0)
    assert [cost.steps_within(room, 50) for _ in range(COST_WINDOW)] == [0] * COST_WINDOW
    assert cost.steps_within(room, 50) == 40


def test_the_median_is_that_of_the_recent_window():
    from flightctl.deadline import WorkCost
    cost = WorkCost(window=4)
    assert not cost.known and cost.median_s(7.0) == 7.0
    for v in (5.0, 1.0, 3.0):
        cost.add(v)
    assert cost.median_s() == 3.0 and cost.worst_s() == 5.0
    for v in (2.0, 8.0, 9.0):                              # 5, 1 fall out of the window
        cost.add(v)
    assert cost.median_s() == pytest.approx(np.median([3.0, 2.0, 8.0, 9.0]))
    assert cost.worst_s() == 9.0


def test_a_share_deadline_is_not_used_up_by_time_the_thread_did_not_run():
    """`ShareDeadline`: past its wall deadline (a preempted process) it still leaves the
    share of this thread's CPU time; once that CPU time is spent it is past."""
    from flightctl.deadline import ShareDeadline

    wall, cpu = [100.0], [5.0]
    d = ShareDeadline(100.010, lambda: wall[0], 0.002, lambda: cpu[0])
    assert d.remaining_s() == pytest.approx(0.010)       # the wall's, the larger
    wall[0] = 100.040                                     # preempted 40 ms: no CPU time
    assert d.remaining_s() == pytest.approx(0.002)        # the whole share is left
    assert d.allows(0.0015) and not d.allows(0.0025)
    cpu[0] = 5.0025                                       # the share spent
    assert d.remaining_s() < 0 and not d.allows(0.0)
