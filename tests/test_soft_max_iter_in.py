"""`qp.soft_max_iter_in` (default 20, as max_iter_in; issue 11 §3, the worst cycle "because of
infeasibility": docs/results/envelope/s13-worst-cycle): the soft QP's own ProxQP limit of inner
iterations per outer one.

The recorded QP (tests/data/deep_slack_soft_qp.npz, by
docs/results/envelope/s13-worst-cycle/record_deep_slack.py) is a soft QP of MPC's failing dive
flight at dp = (0.04, 0, -0.02, 0.06) that needs a slack of 0.74 and took 267 ProxQP
iterations in flight (the cycle with the worst excess of the dive's sample, 1.95x the
median). Judged against quadprog's solution of the same soft QP.
"""

from __future__ import annotations

import os

import numpy as np
import quadprog

from flightctl.config import QPSettings
from flightctl.qp import INFINITY, SLACK_HESSIAN, CondensedQP, ProxQPSolver, SolveStatus

DATA = os.path.join(os.path.dirname(__file__), "data", "deep_slack_soft_qp.npz")


def _recorded():
    d = np.load(DATA)
    n_u, m = d["H"].shape[0], d["C"].shape[0]
    N = n_u // 4
    q = CondensedQP(H=d["H"], g=d["g"], G_x0=np.zeros((n_u, 13)), box_lower=d["box_lower"],
                    box_upper=d["box_upper"], C=d["C"], C_x0=np.zeros((m, 13)),
                    row_lower=d["row_lower"], row_upper=d["row_upper"],
                    A=np.zeros((N, 13, 13)), B=np.zeros((N, 13, 4)), defects=np.zeros((N, 13)),
                    row_offset=np.zeros(m))
    return q, d


def _soft(inner: int):
    q, d = _recorded()
    settings = QPSettings(eps_abs=float(d["eps_abs"]), max_iter=int(d["max_iter"]),
                          soft_max_iter_in=inner)
    s = ProxQPSolver(q.H.shape[0] // 4, q.C.shape[0], settings, float(d["slack_penalty"]),
                     slack_group=d["group"], row_sides=(d["has_lower"], d["has_upper"]))
    s.load(q, soft_next=True)
    sol = s.solve(np.zeros(13), hard_first=False)
    return s, sol


def _soft_by_quadprog():
    """min 1/2 du'H du + g'du + sum_k (c s_k + Z/2 s_k^2) over the box, s >= 0 and
    l_j - s_k <= C_j du <= u_j + s_k (k the row's group), by Goldfarb-Idnani: (du, s)."""
    q, d = _recorded()
    group, c = d["group"], float(d["slack_penalty"])
    n_u, n_s = q.H.shape[0], int(group.max()) + 1
    H = np.zeros((n_u + n_s, n_u + n_s))
    H[:n_u, :n_u] = q.H
    H[n_u:, n_u:] = SLACK_HESSIAN * np.eye(n_s)
    S = np.zeros((len(group), n_s))
    S[np.arange(len(group)), group] = 1.0
    on = np.any(q.C != 0.0, axis=1)
    lo, hi = on & (q.row_lower > -INFINITY / 2), on & (q.row_upper < INFINITY / 2)
    A = np.vstack([np.eye(n_u + n_s), -np.eye(n_u + n_s)[:n_u],
                   np.hstack([q.C[lo], S[lo]]), np.hstack([-q.C[hi], S[hi]])])
    b = np.concatenate([q.box_lower, np.zeros(n_s), -q.box_upper, q.row_lower[lo],
                        -q.row_upper[hi]])
    x = quadprog.solve_qp(H, -np.concatenate([q.g, np.full(n_s, c)]), A.T, b, 0)[0]
    return x[:n_u], x[n_u:]


def test_the_deep_slack_soft_qp_takes_fewer_iterations_with_50_inner_and_the_same_solution():
    """20 inner iterations per outer one (the default): > 150 ProxQP iterations; 50: fewer than
    half of them. Both solutions are quadprog's: the slack to 1e-7, du to 1e-6. The hard
    attempt's solver keeps max_iter_in."""
    ref_du, ref_s = _soft_by_quadprog()
    assert ref_s.max() > 0.5
    old, sol_old = _soft(20)
    new, sol_new = _soft(50)
    assert new.hard.qp.settings.max_iter_in == QPSettings().max_iter_in
    assert new.qp.settings.max_iter_in == 50
    it_old, it_new = old.qp.results.info.iter, new.qp.results.info.iter
    assert it_old > 150 and 2 * it_new < it_old
    for sol in (sol_old, sol_new):
        assert sol.status is SolveStatus.SOLVED
        assert np.abs(sol.slack - ref_s).max() < 1e-7
        assert np.abs(sol.du - ref_du).max() < 1e-6
