"""Tables of nees_closed_loop.py's JSON lines: per (scenario, variant, noise), the mean NEES
over the flights per time window against the two-sided 95 % band chi^2(4 R) / R (R flights),
the ratio RMS error / RMS std per parameter, how often p lies outside c P (the uncapped
ellipsoid of W, c the chi^2(4) 0.99 quantile), and the sim's one-step model error at the
true p.

    python summarise.py IN.jsonl [...]  > table.md

(on the *.compact.jsonl files the column "same, 25..end" covers cycles 25..50 only)
"""

import json
import sys
from collections import defaultdict

import numpy as np
from scipy.stats import chi2

WINDOWS = ((1, 5), (5, 25), (25, 50), (50, 150), (150, 300), (300, None))  # cycles
PERIOD_S = 0.02
C_99 = chi2.ppf(0.99, 4)   # c of W = c P at the default confidence (ellipsoid)


def fmt(values):
    return ", ".join(f"{x:.2g}" for x in values)


def label(r):
    v = json.dumps(r["variant"], sort_keys=True) if r["variant"] else "default"
    return (r["scenario"], r["kind"], v, "noise " + json.dumps(r["noise"]) if r["noise"]
            else "exact")


def main():
    groups, seen = defaultdict(list), set()
    for path in sys.argv[1:]:
        for line in open(path):
            r = json.loads(line)
            key = (*label(r), r["point"])
            if key in seen:        # the same flight flown again in a later pass
                continue
            seen.add(key)
            groups[label(r)].append(r)
    head = ["scenario", "kind", "variant", "estimates", "flights"]
    head += [f"NEES {a * PERIOD_S:.2f}-{(b or 0) * PERIOD_S:.2f} s" if b else
             f"NEES {a * PERIOD_S:.2f} s-end" for a, b in WINDOWS]
    head += ["NEES 1..25 (band)", "RMS err / RMS std 1..25 (gx gy gz mp)",
             "same, 25..end", "p outside c P: cycles 1..25, 26..150, 150..", "failed"]
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    for key, rs in groups.items():
        n = min(len(r["nees"]) for r in rs)
        nees = np.array([r["nees"][:n] for r in rs])
        # the compact files keep err and std for the first 50 cycles only
        m = min(len(r.get("err", r.get("err_first50"))) for r in rs)
        err = np.array([r.get("err", r.get("err_first50"))[:m] for r in rs])
        std = np.array([r.get("std", r.get("std_first50"))[:m] for r in rs])
        mean = nees.mean(axis=0)
        R = len(rs)
        lo, hi = chi2.ppf([0.025, 0.975], 4 * R) / R
        cells = []
        for a, b in WINDOWS:
            w = mean[a:b]
            cells.append(f"{w.mean():.3g}" if len(w) else "-")
        m25 = mean[1:26].mean()
        # the band of a 25-cycle average is not chi^2(100 R)/(25 R): the cycles are
        # correlated; the per-cycle band is the one stated
        def ratio(a, b, err=err, std=std):
            return (np.sqrt((err[:, a:b] ** 2).mean(axis=(0, 1)))
                    / np.sqrt((std[:, a:b] ** 2).mean(axis=(0, 1))))
        cells += [f"{m25:.3g} ([{lo:.2f}, {hi:.2f}])",
                  " ".join(f"{v:.2g}" for v in ratio(1, 26)),
                  " ".join(f"{v:.2g}" for v in ratio(26, m)),
                  " / ".join(f"{np.mean(nees[:, a:b] > C_99):.3f}"
                             for a, b in ((1, 26), (26, 150), (150, None))),
                  str(sum(not r["success"] for r in rs))]
        print("| " + " | ".join([*key[:3], key[3], str(R), *cells]) + " |")
    print()
    print("One-step model error at the true p, x_{k+1} - f(x_k, u_k, p_true), exact "
          "estimates: RMS over the flights (r m, v m/s, q, w rad/s), the largest, and the "
          "lag-1 autocorrelation (median over flights)")
    print()
    print("| scenario | variant | RMS | max | lag-1 |")
    print("| --- | --- | --- | --- | --- |")
    for key, rs in groups.items():
        if key[3] != "exact":
            continue
        rms = np.sqrt(np.mean(np.square([r["model_error_rms"] for r in rs]), axis=0))
        mx = np.max([r["model_error_max"] for r in rs], axis=0)
        lag = np.median([r["model_error_lag1"] for r in rs], axis=0)
        print(f"| {key[0]} | {key[2]} | {fmt(rms)} | {fmt(mx)} | {fmt(lag)} |")


if __name__ == "__main__":
    main()
