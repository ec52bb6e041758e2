"""Offline: which recorded tightened QPs (record_qps.py) are infeasible (an LP, HiGHS), and
what the Farkas certificates look like (support: rows, limits, stages)."""

import sys
from collections import defaultdict

import numpy as np
from scipy.optimize import linprog

TOL = 1e-7
BIG = 1e19


def load(path):
    z = np.load(path)
    qps = defaultdict(dict)
    for k in z.files:
        kind, f, cyc, name = k.split("/")
        qps[(kind, int(f), int(cyc))][name] = z[k]
    return qps


def lp_violation(q):
    """min t s.t. lo - t <= C du <= hi + t, box: (t*, duals of the rows)."""
    C, lo, hi = q["C"], q["lo"], q["hi"]
    n = C.shape[1]
    up, dn = hi < BIG / 2, lo > -BIG / 2
    A = np.vstack([np.hstack([C[up], -np.ones((up.sum(), 1))]),
                   np.hstack([-C[dn], -np.ones((dn.sum(), 1))])])
    b = np.concatenate([hi[up], -lo[dn]])
    c = np.zeros(n + 1)
    c[-1] = 1.0
    bounds = [(a, b_) for a, b_ in zip(q["bl"], q["bu"], strict=True)] + [(0, None)]
    r = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
    y = np.zeros(len(lo))
    marg = -r.ineqlin.marginals
    y[np.where(up)[0]] += marg[:up.sum()]
    y[np.where(dn)[0]] -= marg[up.sum():]
    return r.x[-1], y


def main():
    qps = load(sys.argv[1])
    for key, q in sorted(qps.items()):
        t, y = lp_violation(q)
        R = int(q["R"])
        supp = np.nonzero(np.abs(y) > 1e-9 * np.abs(y).max(initial=1))[0] if t > TOL else []
        desc = ",".join(f"{j // R}:{j % R}{'+' if y[j] > 0 else '-'}" for j in supp)
        print(key, "dec_inf" if q["infeasible"] else "dec_feas", "first" if q["first"] else "",
              "hardfail" if q["hard_failed"] else "", "soft" if q["soft"] else "",
              int(q["iterations"]), f"t={t:.2e}", desc)


if __name__ == "__main__":
    main()
