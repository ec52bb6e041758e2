"""Summary of a campaign's runs.csv so far (a campaign cut short: its own summary.md is
written only when every run is done). Per controller: runs, success, success inside E_p
(P_ie) and outside (P_nie), plant-judged failure reasons, envelope violations, t_p.

Usage: python docs/results/envelope/partial_summary.py RUNS_CSV [RUNS_CSV ...]
"""

import collections
import csv
import sys

import numpy as np


def summarise(path: str) -> str:
    with open(path) as fh:
        runs = list(csv.DictReader(fh))
    by = collections.defaultdict(list)
    for r in runs:
        by[r["controller"]].append(r)
    lines = [f"{path}: {len(runs)} runs",
             "| controller | runs | success [%] | P_ie [%] (runs) | P_nie [%] | failures | "
             "runs with envelope violations | t_p [s] |", "| --- " * 8 + "|"]
    for kind, rs in by.items():
        ok = np.array([r["success"] == "1" for r in rs])
        inside = np.array([r["inside"] == "1" for r in rs])
        reasons = collections.Counter(r["failure_reason"] for r in rs if r["success"] != "1")
        viol = sum(1 for r in rs if r["envelope_violations"] not in ("", "{}"))
        t_p = [float(r["t_pass"]) for r in rs if r["t_pass"] not in ("", "nan")]
        p_ie = f"{100 * ok[inside].mean():.1f} ({inside.sum()})" if inside.any() else "-"
        p_nie = f"{100 * ok[~inside].mean():.1f}" if (~inside).any() else "-"
        tp = f"{np.mean(t_p):.3f} (±{np.std(t_p):.3f})" if t_p else "-"
        lines.append(f"| {kind} | {len(rs)} | {100 * ok.mean():.1f} | {p_ie} | {p_nie} | "
                     f"{', '.join(f'{k} {v}' for k, v in reasons.items()) or 'none'} | "
                     f"{viol} | {tp} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print("\n\n".join(summarise(p) for p in sys.argv[1:]))
