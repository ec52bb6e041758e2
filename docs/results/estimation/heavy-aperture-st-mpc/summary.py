"""Tables of subgrid.py's records: success per variant (P_ie / P_nie / total), t_pass on the
points where every variant passed, and the flights the setting moves.

python docs/results/estimation/heavy-aperture-st-mpc/summary.py RECORDS.jsonl
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict

import numpy as np


def main() -> None:
    recs = [json.loads(line) for line in open(sys.argv[1])]
    by = defaultdict(dict)
    for r in recs:
        by[r["run"]][r["variant"]] = r
    variants = sorted({r["variant"] for r in recs})
    runs = [k for k, v in by.items() if len(v) == len(variants)]
    heavy = [k for k in runs if abs(by[k][variants[0]]["dp"][3] - 0.1) < 1e-9]
    print(f"{len(runs)} points ({len(heavy)} with m_p = +0.1 kg)\n")
    print("| variant | P_ie | P_nie | total | m_p = +0.1 | others | t_pass mean (all pass) "
          "| re-converging cycles per flight (mean, max) |")
    print("|---|---|---|---|---|---|---|---|")
    common = [k for k in runs if all(by[k][v]["success"] for v in variants)]
    for v in variants:
        def rate(keys, v=v):
            n = len(keys)
            s = sum(by[k][v]["success"] for k in keys)
            return f"{s}/{n} ({100 * s / n:.1f} %)" if n else "-"
        ie = [k for k in runs if by[k][v]["inside"]]
        nie = [k for k in runs if not by[k][v]["inside"]]
        others = [k for k in runs if k not in heavy]
        tp = np.mean([by[k][v]["t_pass"] for k in common])
        mc = [by[k][v]["model_changes"] for k in runs]
        print(f"| {v} | {rate(ie)} | {rate(nie)} | {rate(runs)} | {rate(heavy)} | "
              f"{rate(others)} | {tp:.3f} | {np.mean(mc):.2f}, {max(mc)} |")
    a, b = "st-mpc-est", "st-mpc-est-mc2"
    if a in variants and b in variants:
        print(f"\nFlights whose outcome differs between {a} and {b}:\n")
        print("| run | dp | inside E_p | " + " | ".join(variants) + " |")
        print("|---|---|---|" + "---|" * len(variants))
        for k in sorted(runs):
            if by[k][a]["success"] != by[k][b]["success"]:
                cells = " | ".join(
                    f"{'pass' if by[k][v]['success'] else by[k][v]['failure']} "
                    f"t_p {by[k][v]['t_pass']}" for v in variants)
                print(f"| {k} | {by[k][a]['dp']} | {by[k][a]['inside']} | {cells} |")
        both = [k for k in runs if by[k][a]["success"] and by[k][b]["success"]]
        dt = np.array([by[k][b]["t_pass"] - by[k][a]["t_pass"] for k in both])
        print(f"\nt_pass change {b} - {a} on the {len(both)} points both pass: "
              f"{int(np.sum(dt < -1e-9))} earlier, {int(np.sum(dt > 1e-9))} later, "
              f"{int(np.sum(np.abs(dt) <= 1e-9))} equal; mean {dt.mean():+.4f} s, "
              f"min {dt.min():+.3f}, max {dt.max():+.3f}")
        fired = [k for k in runs if by[k][b]["model_changes"] > 0]
        print(f"the re-convergence fired in {len(fired)} of {len(runs)} flights")
        camp = [k for k in runs if by[k][a]["success"] != by[k][a]["campaign_st_mpc_success"]]
        print(f"{a} here against the frozen campaign's ST-MPC outcome: {len(camp)} differ "
              f"{sorted(camp)}")


if __name__ == "__main__":
    main()
