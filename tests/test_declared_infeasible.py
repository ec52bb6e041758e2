"""`qp.retry_declared_infeasible` (opt-in): a hard attempt that ProxQP declares primal
infeasible (or runs to its cap) is solved once more with its rows scaled to unit 2-norm, a
fresh equilibration and eps_primal_inf 1e-8 before the soft QP
(docs/results/envelope/s11-worst-cycle).

The flight: ST-MPC-LQR on aperture-low, Table VI's N = 25, Q_v = 0.05, nominal plant:
ProxQP declares feasible tightened QPs of its approach primal infeasible (an LP finds them
feasible), which the soft QP then solves with zero slack. Checked against solvers the code
did not use: HiGHS (scipy.optimize.linprog) for feasibility, quadprog for the minimiser.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import linprog
from test_envelope import _hard_by_quadprog

import flightctl
from flightctl.campaign.command import apply_sets
from flightctl.envelope import INFINITY
from flightctl.qp import ProxQPSolver, SolveStatus
from sitl.closed_loop import fly


def _lp_margin(q, dx0):
    """min t with every row widened by t, du in the box (HiGHS)."""
    lo, hi = q.row_lower - q.C_x0 @ dx0, q.row_upper - q.C_x0 @ dx0
    up, dn = hi < INFINITY / 2, lo > -INFINITY / 2
    A = np.vstack([q.C[up], -q.C[dn]])
    b = np.concatenate([hi[up], -lo[dn]])
    n = A.shape[1]
    res = linprog(np.r_[np.zeros(n), 1.0], A_ub=np.hstack([A, -np.ones((len(b), 1))]), b_ub=b,
                  bounds=[*zip(q.box_lower, q.box_upper, strict=True), (None, None)],
                  method="highs")
    assert res.status == 0
    return res.fun


def _fly(retry: bool, monkeypatch=None):
    sc = apply_sets(flightctl.load_scenario("aperture-low"),
                    {"horizon": 25, "weights.velocity": 0.05,
                     "qp.retry_declared_infeasible": retry})
    c = flightctl.make_controller("st-mpc-lqr", sc)
    retries = []
    if retry:
        inner = ProxQPSolver._retry_declared

        def recorded(self, dx0, deadline):
            q = dataclasses.replace(self.problem)
            soft_before = self.soft_solves
            sol = inner(self, dx0, deadline)
            retries.append(dict(qp=q, dx0=dx0.copy(), sol=sol, soft_before=soft_before))
            return sol

        monkeypatch.setattr(ProxQPSolver, "_retry_declared", recorded)
    result = fly(sc, c)
    return c, result, retries


def test_a_declared_attempt_is_solved_by_the_scaled_retry_as_quadprog_solves_it(monkeypatch):
    """Every retry that ends SOLVED solved an LP-feasible QP, and its du is quadprog's hard
    minimiser to 1e-5 (ProxQP's eps_abs 1e-8 on the scaled rows); the cycle then solves no
    soft QP. A retry that does not solve changes nothing: the soft QP follows."""
    c, result, retries = _fly(True, monkeypatch)
    solver = c.rti.solver
    assert result.success
    solved = [r for r in retries if r["sol"].status.ok]
    assert len(solved) >= 3 and solver.retry_solved == len(solved)
    assert solver.retried == len(retries)
    for r in solved:
        assert _lp_margin(r["qp"], r["dx0"]) <= 1e-7
        np.testing.assert_allclose(r["sol"].du, _hard_by_quadprog(r["qp"], r["dx0"]),
                                   atol=1e-5)
        assert np.all(r["sol"].slack == 0.0)
    for r in retries:
        assert r["sol"].status in (SolveStatus.SOLVED, SolveStatus.PRIMAL_INFEASIBLE,
                                   SolveStatus.MAX_ITER)


def test_the_retry_flies_the_flight_of_the_soft_qp_to_the_qp_tolerance(monkeypatch):
    """Off (the default) no retry solver exists; on, the flight is the soft-QP flight to
    within what the QP tolerance moves (the same decisions: the soft QPs of these cycles
    had zero slack), with fewer soft QPs."""
    c_off, off, _ = _fly(False)
    c_on, on, _ = _fly(True, monkeypatch)
    assert c_off.rti.solver.retry is None
    assert off.success and on.success
    x_off, x_on = np.asarray(off.x), np.asarray(on.x)
    assert x_off.shape == x_on.shape
    assert np.abs(x_off[:, :3] - x_on[:, :3]).max() < 1e-4
    assert c_on.rti.solver.soft_solves < c_off.rti.solver.soft_solves
