"""The probe's QPs (probe_slacks.py with PROBE_NPZ) that HiGHS finds feasible, judged by
quadprog's hard minimiser: the sum of |mu_j| over the keep-out group's rows (the exact
penalty needs slack_penalty above it), the same weighted by the rows' 2-norms, the stages of
the active keep-out rows and their least 2-norm.
Usage (PYTHONPATH = the tree, cwd = the tree): python multipliers.py PROBE.jsonl PROBE.npz"""
import json
import sys

import numpy as np
import quadprog

sys.path.insert(0, "tests")
from test_scaled_hard_attempt import _recorded  # noqa: E402

from flightctl.qp import INFINITY  # noqa: E402


def hard_multipliers(q):
    H, C = q.H, q.C
    n, m = H.shape[0], C.shape[0]
    lo, hi = q.row_lower > -INFINITY / 2, q.row_upper < INFINITY / 2
    A = np.vstack([np.eye(n), -np.eye(n), C[lo], -C[hi]])
    b = np.concatenate([q.box_lower, -q.box_upper, q.row_lower[lo], -q.row_upper[hi]])
    lam = quadprog.solve_qp(H, -q.g, A.T, b, 0)[4]
    mu = np.zeros(m)
    mu[lo] += lam[2 * n:2 * n + lo.sum()]
    mu[hi] += lam[2 * n + lo.sum():]
    return mu


rows = [json.loads(v) for v in open(sys.argv[1]) if v.startswith("{") and "flight" not in v]
d = np.load(sys.argv[2])
group = d["group"]
R = int(group.max()) + 1
KEEP_OUT = R - 1           # track-keep-out's rows: floor, tilt, speed x2, keep-out
for n, r in enumerate(rows):
    if r["lp_margin"] >= 0:
        continue
    q, _ = _recorded(sys.argv[2], prefix=f"q{n}_")
    mu, norm = np.abs(hard_multipliers(q)), np.linalg.norm(q.C, axis=1)
    on = (group == KEEP_OUT) & (mu > 1e-6)
    print(f"{n} {r['phase']} HiGHS {r['lp_margin']:.2g} slack {r['slack']:.2g} escalated "
          f"{r['escalated']}: sum |mu| {mu[group == KEEP_OUT].sum():.3g}, sum |mu| |C_j| "
          f"{(mu * norm)[group == KEEP_OUT].sum():.3g}, active stages "
          f"{(np.flatnonzero(on) // R + 1).tolist()}, least |C_j| "
          f"{norm[on].min() if on.any() else float('nan'):.2g}")
