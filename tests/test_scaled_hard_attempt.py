"""`qp.scaled_hard_attempt` and `qp.hard_attempt_after_slack` (opt-in; issue 11 §3, the worst
cycle "because of infeasibility": docs/results/envelope/s12-worst-cycle).

The recorded QP (tests/data/declared_feasible_qp.npz, by
docs/results/envelope/s12-worst-cycle/record_declared.py) is a tightened QP of ST-MPC-LQR's
nominal aperture-low flight (N = 25, Q_v = 0.05) that ProxQP's hard attempt declares primal
infeasible although it is feasible: that cycle then paid the attempt and the soft QP. It is
judged by solvers the code does not use: HiGHS (scipy.optimize.linprog) for feasibility,
quadprog for the minimiser.
"""

from __future__ import annotations

import os

import numpy as np
from test_declared_infeasible import _lp_margin
from test_envelope import _hard_by_quadprog

import flightctl
from flightctl.campaign.command import apply_sets
from flightctl.config import QPSettings
from flightctl.qp import CondensedQP, ProxQPSolver, SolveStatus
from sitl.closed_loop import fly

DATA = os.path.join(os.path.dirname(__file__), "data", "declared_feasible_qp.npz")


def _recorded(path=DATA, prefix=""):
    """A recorded condensed QP (npz of its H, g, C, bounds, names after `prefix`) and the
    file's arrays."""
    d = np.load(path)
    H, C = d[prefix + "H"], d[prefix + "C"]
    n_u, m = H.shape[0], C.shape[0]
    N = n_u // 4
    q = CondensedQP(H=H, g=d[prefix + "g"], G_x0=np.zeros((n_u, 13)),
                    box_lower=d[prefix + "box_lower"], box_upper=d[prefix + "box_upper"], C=C,
                    C_x0=np.zeros((m, 13)), row_lower=d[prefix + "row_lower"],
                    row_upper=d[prefix + "row_upper"], A=np.zeros((N, 13, 13)),
                    B=np.zeros((N, 13, 4)), defects=np.zeros((N, 13)), row_offset=np.zeros(m))
    return q, d


def _solver(d, scaled: bool) -> ProxQPSolver:
    settings = QPSettings(eps_abs=float(d["eps_abs"]), max_iter=int(d["max_iter"]),
                          max_iter_in=int(d["max_iter_in"]), scaled_hard_attempt=scaled)
    return ProxQPSolver(d["H"].shape[0] // 4, d["C"].shape[0], settings,
                        float(d["slack_penalty"]), slack_group=d["group"],
                        row_sides=(d["has_lower"], d["has_upper"]))


def test_the_recorded_qp_is_feasible_and_the_default_attempt_declares_it_infeasible():
    """The regression: HiGHS finds the rows satisfiable (margin <= 0), yet the default hard
    attempt fails and the soft QP is needed (with zero slack)."""
    q, d = _recorded()
    assert _lp_margin(q, np.zeros(13)) <= 1e-9
    s = _solver(d, scaled=False)
    s.load(q)
    sol = s.solve(np.zeros(13))
    assert s.soft_solves == 1
    assert sol.status.ok and float(sol.slack.max()) <= 1e-9
    np.testing.assert_allclose(sol.du, _hard_by_quadprog(q, np.zeros(13)), atol=1e-5)


def test_the_scaled_hard_attempt_solves_the_recorded_qp_in_one_attempt_as_quadprog_does():
    """With `qp.scaled_hard_attempt`: one attempt, SOLVED, no soft QP; du is quadprog's hard
    minimiser to 1e-5, its row multipliers (scaled back) are those of the unscaled rows: the
    KKT stationarity H du + g + C'y + box = 0 holds for them."""
    q, d = _recorded()
    s = _solver(d, scaled=True)
    s.load(q)
    sol = s.solve(np.zeros(13))
    assert sol.status is SolveStatus.SOLVED and s.soft_solves == 0
    assert np.all(sol.slack == 0.0)
    np.testing.assert_allclose(sol.du, _hard_by_quadprog(q, np.zeros(13)), atol=1e-5)
    grad = q.H @ sol.du + q.g + q.C.T @ sol.row_multipliers + sol.box_multipliers.ravel()
    assert np.abs(grad).max() < 1e-5 * max(1.0, np.abs(q.g).max())


def _flight(**sets):
    sc = apply_sets(flightctl.load_scenario("aperture-low"),
                    {"horizon": 25, "weights.velocity": 0.05, **sets})
    c = flightctl.make_controller("st-mpc-lqr", sc)
    soft_zero = []
    inner = ProxQPSolver.solve

    def solve(self, dx0, deadline=None, hard_first=True, certify_slack=None):
        before = self.soft_solves
        sol = inner(self, dx0, deadline, hard_first=hard_first, certify_slack=certify_slack)
        if self.soft and self.soft_solves > before and sol.status.ok:
            soft_zero.append(float(sol.slack.max()) <= 1e-7)
        return sol

    ProxQPSolver.solve = solve
    try:
        res = fly(sc, c)
    finally:
        ProxQPSolver.solve = inner
    return res, soft_zero


def test_with_both_settings_the_flight_solves_no_soft_qp_that_needs_no_slack():
    """ST-MPC-LQR's nominal aperture-low flight: by default, soft QPs whose slack is zero
    (a declared feasible attempt; an untightened QP solved soft at once after a slack);
    with both settings none, and the flight is the same to the QP tolerance's effect."""
    base, soft_base = _flight()
    both, soft_both = _flight(**{"qp.scaled_hard_attempt": True,
                                 "qp.hard_attempt_after_slack": True})
    assert base.success and both.success
    assert sum(soft_base) >= 3
    assert sum(soft_both) == 0
    assert np.abs(np.asarray(base.x)[:, :3] - np.asarray(both.x)[:, :3]).max() < 1e-4
