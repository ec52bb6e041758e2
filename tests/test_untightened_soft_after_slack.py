"""`qp.untightened_soft_after_slack` (opt-in; issue 11 §3, the worst cycle "because of
infeasibility": docs/results/envelope/s13-worst-cycle): where a cycle's tightened QP needed a
slack, its untightened re-solve is the soft QP at once, without the hard attempt that on
track-keep-out ran to its cap before that same soft QP.

Judged on the plant's flights and against a solver the code does not use: each untightened QP
so solved is solved again by quadprog (Goldfarb-Idnani), the hard QP where ProxQP's soft QP
found no slack (the exact penalty: the same minimiser), the soft QP itself where it found one.
"""

from __future__ import annotations

import copy

import numpy as np
from test_envelope import _hard_by_quadprog
from test_infeasible_cycles import _soft_by_quadprog as soft_by_quadprog

import flightctl
from flightctl import rti as rtim
from flightctl.campaign.command import apply_sets
from flightctl.rti import SLACK_TOL
from sitl.closed_loop import fly

# ProxQP's solutions of the keep-out QPs are 1e-4 from quadprog's (eps_abs 1e-8 on its scaled
# residuals, keep-out multipliers up to ~1e4; its hard attempt's solutions alike)
DU_TOL = 1e-3
SETTINGS = {"qp.scaled_hard_attempt": True, "qp.hard_attempt_after_slack": True}


def _soft_by_quadprog(q, dx0, solver):
    """`solver`'s soft QP of q by Goldfarb-Idnani (test_infeasible_cycles' reference): (du, s)."""
    return soft_by_quadprog(q, dx0, np.argmax(solver._group_matrix, axis=1), solver._lower,
                            solver._upper, solver.slack_penalty)


def _fly(kind: str, dp, on: bool):
    """The flight and, per untightened re-solve, (hard_first, its QP, dx0, solution, soft
    solves it ran, whether its solution's iterations are the soft QP's alone)."""
    sc = apply_sets(flightctl.load_scenario("track-keep-out"),
                    {**SETTINGS, "qp.untightened_soft_after_slack": on})
    c = flightctl.make_controller(kind, sc)
    recorded = []
    inner = rtim.RTI._solve_untightened

    def solve_untightened(self, dx0, deadline=None, hard_first=None):
        s = self.solver
        before = s.soft_solves
        sol = inner(self, dx0, deadline, hard_first=hard_first)
        recorded.append((hard_first, copy.deepcopy(self.prepared.condensed), dx0.copy(), sol,
                         s.soft_solves - before,
                         sol.iterations == int(s.qp.results.info.iter)))
        return sol

    rtim.RTI._solve_untightened = solve_untightened
    try:
        res = fly(sc, c, dp=dp)
    finally:
        rtim.RTI._solve_untightened = inner
    return res, recorded, c.rti.solver


def test_the_untightened_qp_after_a_slack_is_the_soft_qp_alone_with_quadprogs_solution():
    """ST-MPC-LQR and zoRO on two grid points of track-keep-out: the untightened re-solves
    after a tightened QP that needed a slack run one soft QP and no hard attempt (its
    iterations are the soft QP's alone), and each solution is quadprog's: the hard
    minimiser where the slack is zero (SLACK_TOL), the soft QP's (slack to 1e-7) where not."""
    checked = 0
    for kind, dp in (("st-mpc-lqr", [0.02, -0.02, 0.02, -0.1]),
                     ("zoro", [0.04, 0.0, -0.02, 0.06])):
        _, recorded, solver = _fly(kind, dp, on=True)
        for hard_first, q, dx0, sol, soft_solves, soft_alone in recorded:
            if hard_first is not False:
                continue
            assert sol.status.ok and soft_solves == 1 and soft_alone
            if float(sol.slack.max()) <= SLACK_TOL:
                ref = _hard_by_quadprog(q, dx0)
            else:
                ref, slack = _soft_by_quadprog(q, dx0, solver)
                assert np.abs(sol.slack - slack).max() < 1e-7
            assert np.abs(sol.du - ref).max() < DU_TOL
            checked += 1
    assert checked >= 3


def test_the_flight_is_the_same_without_the_untightened_hard_attempt():
    """ST-MPC-LQR's flight at a grid point of track-keep-out: with the setting, the same
    plant path (to the QP tolerance's effect; 0 when recorded) and the same outcome, and the
    re-solves it changes did run soft at once."""
    base, rec_base, _ = _fly("st-mpc-lqr", [0.02, -0.02, 0.02, -0.1], on=False)
    new, rec_new, _ = _fly("st-mpc-lqr", [0.02, -0.02, 0.02, -0.1], on=True)
    assert base.success and new.success
    assert not any(r[0] is False for r in rec_base)
    assert any(r[0] is False for r in rec_new)
    assert np.abs(np.asarray(base.x)[:, :3] - np.asarray(new.x)[:, :3]).max() < 1e-4
