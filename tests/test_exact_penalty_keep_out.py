"""Issue 11 §3's exact-penalty promise (the soft QP gives the hard QP's solution whenever that
is feasible) on the QP where the fixed penalty breaks it, and `qp.penalty_escalations`
(opt-in), which keeps it (docs/results/envelope/s14-penalty).

tests/data/keep_out_capped_qps.npz ("slack": s13-worst-cycle/record_capped.py) is a tightened
QP of ST-MPC on track-keep-out (dp = (0.02, -0.02, 0.02, -0.1)) that HiGHS finds feasible, by
a margin of 2.6e-5, but whose hard minimiser has keep-out multipliers summing to 6.8e4
against slack_penalty 1e4: below the rule's bound (c > the sum of |mu| of a slack group), so
the fixed-penalty soft QP takes a slack and the cycle drops its tubes. With one escalation
(c = 1e5 for the keep-out group) the soft QP is the hard QP. A truly infeasible QP (HiGHS's
margin > 0) still ends with its slack, after at most the allowed escalations.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
from test_declared_infeasible import _lp_margin
from test_envelope import _hard_by_quadprog
from test_infeasible_cycles import _soft_by_quadprog
from test_scaled_hard_attempt import _recorded as recorded_qp

from flightctl.config import QPSettings
from flightctl.qp import INFINITY, PENALTY_ESCALATION, ProxQPSolver
from flightctl.rti import RTI, SLACK_TOL

DATA = os.path.join(os.path.dirname(__file__), "data", "keep_out_capped_qps.npz")
DEEP = os.path.join(os.path.dirname(__file__), "data", "deep_slack_soft_qp.npz")
Z = np.zeros(13)


def _recorded(kind: str):
    return recorded_qp(DATA, prefix=f"{kind}_")


def _soft(q, d, escalations: int, predict: bool = False):
    settings = QPSettings(penalty_escalations=escalations, predict_infeasibility=predict)
    solver = ProxQPSolver(q.H.shape[0] // 4, q.C.shape[0], settings, float(d["slack_penalty"]),
                          slack_group=d["group"], row_sides=(d["has_lower"], d["has_upper"]))
    solver.load(q, soft_next=True)
    sol = solver.solve(Z, hard_first=False)
    assert sol.status.ok
    return solver, sol


def _narrowed(delta: float):
    """The "slack" QP with every finite row bound moved inwards by delta: infeasible by
    delta - 2.6e-5 (HiGHS's margin grows by delta), as near-degenerate as the original."""
    q, d = _recorded("slack")
    lo, hi = q.row_lower, q.row_upper
    return dataclasses.replace(q, row_lower=np.where(lo > -INFINITY / 2, lo + delta, lo),
                               row_upper=np.where(hi < INFINITY / 2, hi - delta, hi)), d


def test_the_fixed_penalty_takes_a_slack_on_the_feasible_keep_out_qp():
    """The defect, as the default (no escalation) has it: HiGHS feasible, quadprog's soft QP
    at c = 1e4 takes a slack (so it is the penalty, not ProxQP), and so does ProxQP's."""
    q, d = _recorded("slack")
    assert _lp_margin(q, Z) < 0
    c = float(d["slack_penalty"])
    _, slack_ref = _soft_by_quadprog(q, Z, d["group"], d["has_lower"], d["has_upper"], c)
    _, sol = _soft(q, d, 0)
    assert slack_ref.max() > 1e-5 and sol.slack.max() > 1e-5


@pytest.mark.parametrize("kind", [
    "zero",      # feasible by 4.1e-3, multipliers 3.7e3 < c: exact without escalation
    "slack",     # feasible by 2.6e-5, multipliers 6.8e4 > c: one escalation (c = 1e5)
])
@pytest.mark.parametrize("predict", [False, True])   # ProxQP's mu_in of the first solve
def test_the_soft_qp_is_the_hard_qp_where_that_is_feasible(kind, predict):
    q, d = _recorded(kind)
    assert _lp_margin(q, Z) < 0                     # feasible (HiGHS)
    hard = _hard_by_quadprog(q, Z)
    solver, sol = _soft(q, d, 1, predict)
    assert sol.slack.max() <= 1e-9, sol.slack
    assert solver.escalated_solves == (kind == "slack")
    # the escalated solve at ProxQP's eps_abs 1e-8 is quadprog's hard minimiser to 1e-6; the
    # unescalated "zero" QP is ProxQP at its keep-out accuracy (1.2e-4 from quadprog's)
    np.testing.assert_allclose(sol.du, hard, atol=1e-6 if kind == "slack" else 1e-3)
    # the raised penalty is the solve's own: the next solve starts from c again
    assert np.all(solver._g(q.g)[q.H.shape[0]:] == float(d["slack_penalty"]))


@pytest.mark.parametrize("delta", [1e-4, 1e-3, 1e-2])
def test_an_infeasible_qp_keeps_its_slack_after_at_most_the_allowed_escalations(delta):
    """Infeasible by HiGHS (the independent judge); the soft QP's multipliers do not prove it
    at c = 1e4, so it is escalated, at most twice, and ends with a slack: that of quadprog's
    soft QP at the penalty reached (the minimum violation, HiGHS's margin, to 1 %)."""
    q, d = _narrowed(delta)
    margin = _lp_margin(q, Z)
    assert margin > 0.5 * delta
    solver, sol = _soft(q, d, 2)
    assert 1 <= solver.escalated_solves <= 2 and solver.escalated_to_zero == 0
    assert sol.slack.max() > SLACK_TOL
    c = float(d["slack_penalty"]) * PENALTY_ESCALATION ** solver.escalated_solves
    du_ref, slack_ref = _soft_by_quadprog(q, Z, d["group"], d["has_lower"], d["has_upper"], c)
    np.testing.assert_allclose(sol.slack, slack_ref, atol=1e-7)
    np.testing.assert_allclose(sol.du, du_ref, atol=1e-5)
    assert abs(sol.slack.max() - margin) <= 0.01 * margin


def test_a_deep_slack_qp_is_proved_infeasible_by_its_multipliers_and_not_escalated():
    """The dive's recorded soft QP (slack 0.74, HiGHS margin 0.65): its own row multipliers
    prove the slack needed, so no re-solve runs and the solution is the unescalated one."""
    q, d = recorded_qp(DEEP)
    assert _lp_margin(q, Z) > 0.5
    settings = QPSettings(eps_abs=float(d["eps_abs"]), max_iter=int(d["max_iter"]),
                          penalty_escalations=2)
    solver = ProxQPSolver(q.H.shape[0] // 4, q.C.shape[0], settings, float(d["slack_penalty"]),
                          slack_group=d["group"], row_sides=(d["has_lower"], d["has_upper"]))
    solver.load(q, soft_next=True)
    sol = solver.solve(Z, hard_first=False)
    assert sol.status.ok and solver.escalated_solves == 0
    _, slack_ref = _soft_by_quadprog(q, Z, d["group"], d["has_lower"], d["has_upper"],
                                     float(d["slack_penalty"]))
    np.testing.assert_allclose(sol.slack, slack_ref, atol=1e-7)


def test_in_flight_the_escalated_soft_qps_are_the_hard_qps():
    """ST-MPC on track-keep-out at the recorded QP's dp with `qp.penalty_escalations` = 1:
    soft QPs that needed a slack at c = 1e4 and lost it at 1e5 are the hard QP's minimiser by
    quadprog (to ProxQP's accuracy on these QPs), HiGHS finds each feasible; no solve is
    escalated twice, no cycle runs two escalated re-solves, and a solve after an infeasible
    one of its kind is not escalated (`RTI`'s rule)."""
    import flightctl
    from flightctl.campaign.command import apply_sets
    from sitl.closed_loop import fly

    sc = apply_sets(flightctl.load_scenario("track-keep-out"), {"qp.penalty_escalations": 1})
    c = flightctl.make_controller("st-mpc", sc)
    calls, inner = [], ProxQPSolver.solve

    def recorded(self, dx0, deadline=None, hard_first=True, certify_slack=None):
        before = (self.soft_solves, self.escalated_solves)
        top, escalate = self._escalation_depth == 0, self.escalate
        q = dataclasses.replace(self.problem) if self.problem is not None else None
        sol = inner(self, dx0, deadline, hard_first, certify_slack)
        if top and self.soft and self.soft_solves > before[0]:
            calls.append(dict(q=q, dx0=dx0.copy(), sol=sol, escalate=escalate,
                              escalated=self.escalated_solves - before[1]))
        return sol

    per_cycle, cycle_solve = [], RTI.solve

    def cycle(self, *a, **k):
        before = self.solver.escalated_solves
        out = cycle_solve(self, *a, **k)
        per_cycle.append(self.solver.escalated_solves - before)
        return out

    ProxQPSolver.solve, RTI.solve = recorded, cycle
    try:
        fly(sc, c, dp=[0.02, -0.02, 0.02, -0.1])
    finally:
        ProxQPSolver.solve, RTI.solve = inner, cycle_solve
    assert max(per_cycle) == 1                     # at most one escalated re-solve a cycle
    assert all(call["escalated"] <= 1 for call in calls)
    assert all(call["escalate"] or call["escalated"] == 0 for call in calls)
    zeroed = [call for call in calls if call["escalated"] and call["sol"].slack.max() <= SLACK_TOL]
    assert len(zeroed) >= 2
    for call in zeroed:
        q, dx0, sol = call["q"], call["dx0"], call["sol"]
        assert _lp_margin(q, dx0) < 0
        # ProxQP at its keep-out accuracy (eps_abs 1e-8; these: median 9e-7, max 1.2e-4 from
        # quadprog; the recorded QP above: 1.7e-7)
        np.testing.assert_allclose(sol.du, _hard_by_quadprog(q, dx0), atol=1e-3)


def test_an_escalation_with_no_room_before_the_deadline_leaves_the_slacked_solution():
    """The re-solve is capped by the cycle's deadline like any solve: with no room left the
    first soft solution (its slack, its du, SOLVED) is returned, as without escalation."""
    from flightctl.deadline import Deadline

    q, d = _recorded("slack")
    _, plain = _soft(q, d, 0)
    settings = QPSettings(penalty_escalations=1)
    solver = ProxQPSolver(q.H.shape[0] // 4, q.C.shape[0], settings, float(d["slack_penalty"]),
                          slack_group=d["group"], row_sides=(d["has_lower"], d["has_upper"]))
    solver.load(q, soft_next=True)
    # the first soft solve's cost is unknown, so it runs uncapped; the re-solve sees its
    # measured cost against a deadline already past
    sol = solver.solve(Z, Deadline(0.0, clock=lambda: 1.0), hard_first=False)
    assert sol.status.ok and solver.escalated_solves == 1 and solver.escalated_to_zero == 0
    assert sol.slack.max() > 1e-5
    np.testing.assert_allclose(sol.du, plain.du, atol=1e-12)
    np.testing.assert_allclose(sol.slack, plain.slack, atol=1e-12)
