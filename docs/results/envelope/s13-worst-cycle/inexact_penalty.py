"""The recorded track-keep-out QPs (`record_capped.py`, data/keep_out_capped_qps.npz) judged by
solvers the code does not use: HiGHS's feasibility margin of the hard QP (min t with every row
widened by t; < 0: feasible), quadprog's hard minimiser and its row multipliers summed per
slack group against the penalty c (the exact penalty needs c > that sum), and quadprog's
soft QP's slacks. Usage (PYTHONPATH = the tree, cwd = the tree): python inexact_penalty.py NPZ"""
import sys

import numpy as np
import quadprog

sys.path.insert(0, "tests")
from test_declared_infeasible import _lp_margin  # noqa: E402
from test_scaled_hard_attempt import _recorded as recorded_qp  # noqa: E402
from test_untightened_soft_after_slack import _soft_by_quadprog  # noqa: E402

from flightctl.qp import INFINITY  # noqa: E402

d = np.load(sys.argv[1])


class _Groups:       # what _soft_by_quadprog reads of a solver
    def __init__(self, group, c):
        self.n_s = int(group.max()) + 1
        self._group_matrix = np.zeros((len(group), self.n_s))
        self._group_matrix[np.arange(len(group)), group] = 1.0
        self.slack_penalty = c
        self._lower = self._upper = np.ones(len(group), dtype=bool)   # both sides


for kind in ("zero", "slack"):
    if f"{kind}_H" not in d:
        continue
    q, _ = recorded_qp(sys.argv[1], prefix=f"{kind}_")
    H, C = q.H, q.C
    n, m = H.shape[0], C.shape[0]
    lo, hi = q.row_lower > -INFINITY / 2, q.row_upper < INFINITY / 2
    A = np.vstack([np.eye(n), -np.eye(n), C[lo], -C[hi]])
    b = np.concatenate([q.box_lower, -q.box_upper, q.row_lower[lo], -q.row_upper[hi]])
    lam = quadprog.solve_qp(H, -q.g, A.T, b, 0)[4]
    mu = np.zeros(m)
    mu[lo] += lam[2 * n:2 * n + lo.sum()]
    mu[hi] += lam[2 * n + lo.sum():]
    group, c = d["group"], float(d["slack_penalty"])
    sums = [float(mu[group == k].sum()) for k in range(group.max() + 1)]
    _, s = _soft_by_quadprog(q, np.zeros(13), _Groups(group, c))
    print(f"{kind}: HiGHS margin {_lp_margin(q, np.zeros(13)):.2g} (< 0: feasible); "
          f"hard multipliers per group {[round(v, 1) for v in sums]} against c = {c:g}; "
          f"quadprog's soft slacks {[float(f'{v:.2g}') for v in s]}")
