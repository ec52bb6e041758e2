"""NEES over time (mean over the flights, log scale) per variant, against the two-sided
95 % band of a per-cycle mean over R flights, chi^2(4 R) / R; one panel per scenario.

    python plot_nees.py OUT.png [--exact | --noise] IN.jsonl [...]
"""

import json
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")   # files only
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import chi2  # noqa: E402

PERIOD_S = 0.02
NAMES = {"{}": "defaults",
         '{"estimation.innovation_std": [1e-07, 3e-06, 5e-08, 2e-07]}':
             "R = model_error_std (2x the largest model error)",
         '{"estimation.innovation_std": [6e-09, 3.3e-07, 3e-09, 7e-09]}':
             "R = long-run RMS model error",
         '{"estimation.innovation_std": [2e-09, 1.1e-07, 1e-09, 2.3e-09]}':
             "R = long-run RMS / 3",
         '{"estimation.random_walk": [0, 0, 0, 0]}': "no random walk",
         '{"estimation.prior_std_factor": 0.25}': "prior and dp a quarter of the box",
         '{"estimation.model_error_std": [1e-06, 3e-05, 5e-07, 2e-06]}': "model_error_std x10",
         '{"estimation.model_error_std": [1e-05, 0.0003, 5e-06, 2e-05]}':
             "model_error_std x100"}


def main():
    out, paths = sys.argv[1], sys.argv[2:]
    only = None
    if paths and paths[0] in ("--exact", "--noise"):
        only, paths = paths[0] == "--noise", paths[1:]
    groups, seen = defaultdict(list), set()
    for path in paths:
        for line in open(path):
            r = json.loads(line)
            if only is not None and bool(r["noise"]) != only:
                continue
            v = json.dumps(r["variant"], sort_keys=True)
            key = (r["scenario"], r["kind"], v, json.dumps(r["noise"]), r["point"])
            if key in seen:        # the same flight flown again in a later pass
                continue
            seen.add(key)
            name = NAMES.get(v, v) + (", odometry noise (joint filter)" if r["noise"] else
                                       ", exact estimates")
            groups[(r["scenario"], name)].append(r["nees"])
    scenarios = sorted({s for s, _ in groups})
    fig, axes = plt.subplots(1, len(scenarios), figsize=(7 * len(scenarios), 4.5),
                             squeeze=False, sharey=True)
    for ax, sc in zip(axes[0], scenarios, strict=True):
        R = None
        for (s, name), runs in sorted(groups.items()):
            if s != sc:
                continue
            n = min(len(x) for x in runs)
            mean = np.array([x[:n] for x in runs]).mean(axis=0)
            t = np.arange(n) * PERIOD_S
            ax.semilogy(t[1:], mean[1:], label=f"{name}, {len(runs)} flights")
            R = len(runs) if R is None else min(R, len(runs))
        lo, hi = chi2.ppf([0.025, 0.975], 4 * R) / R
        ax.axhspan(lo, hi, color="0.85", label=f"95 % band of the mean ({R} flights)")
        ax.axhline(4.0, color="k", lw=0.5)
        ax.set_xscale("log")
        ax.set_title(f"{sc}: closed-loop NEES of p (ST-MPC, dp from the prior)")
        ax.set_xlabel("flight time [s]")
        ax.set_ylabel("mean NEES (4 dof)")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
