"""Offline: which recorded tightened QPs (record_qps.py) `pair_certificate` proves
infeasible, against what the code decided (the soft QP or a certificate) and an LP (HiGHS,
analyse_qps.lp_violation, rows widened by 1e-7), with the test's CPU per QP.

python coverage.py REC.npz [REC.npz ...]   (PYTHONPATH = the tree with pair_certificate)
"""

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from analyse_qps import load, lp_violation  # noqa: E402

from flightctl.qp import CondensedQP, infeasibility_margin, pair_certificate  # noqa: E402

TOL = 1e-7


def main():
    counts, times, lp_disagree = {}, {}, []
    for path in sys.argv[1:]:
        scen = os.path.basename(path)[:-4]
        for key, q in sorted(load(path).items()):
            p = CondensedQP(None, None, None, q["bl"], q["bu"], q["C"],
                            np.zeros((len(q["lo"]), 13)), q["lo"], q["hi"],
                            None, None, None, None)
            start = time.thread_time()
            y = pair_certificate(p, np.zeros(13), TOL)
            times.setdefault(bool(q["infeasible"]), []).append(time.thread_time() - start)
            proved = y is not None and infeasibility_margin(p, np.zeros(13), y, TOL) > 0.0
            lp_t, _ = lp_violation(q)
            assert not proved or lp_t > TOL, key       # a proof: the LP agrees
            if bool(q["infeasible"]) != (lp_t > TOL):
                lp_disagree.append((scen, key, bool(q["infeasible"]), lp_t))
            cls = ("decided infeasible" if q["infeasible"] else "decided feasible")
            if q["infeasible"] and q["first"]:
                cls += ", first of a stretch"
            c = counts.setdefault((scen, key[0], cls), [0, 0])
            c[0] += 1
            c[1] += proved
    print("| scenario | controller | QPs | proved by pair_certificate |")
    print("|---|---|---|---|")
    for (scen, kind, cls), (n, k) in sorted(counts.items()):
        print(f"| {scen} | {kind} | {cls} | {k} / {n} |")
    for inf, t in sorted(times.items()):
        t = np.array(t) * 1e6
        print(f"\ntest CPU on QPs decided {'infeasible' if inf else 'feasible'}: median "
              f"{np.median(t):.0f} us, p90 {np.percentile(t, 90):.0f}, max {t.max():.0f}")
    print("\ndecision against the LP (rows widened by 1e-7), where they differ:", lp_disagree)


if __name__ == "__main__":
    main()
