"""Tables of compare.py's records: per class of recorded QP (slack: the product's soft QP
took a slack > 1e-7; soft: the soft QP ran, zero slack; hard: the hard attempt solved it)
and method, over all files and per scenario.

Usage: python summary.py COMPARE.jsonl > summary.md
"""

import gzip
import json
import re
import sys
from collections import defaultdict

import numpy as np

METHODS = ("product", "plain", "closest", "closest_rows", "closest_rows8")
ENDED = {"solved", "PROXQP_SOLVED", "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE"}


def cls(r):
    return "slack" if r["rec_slack"] > 1e-7 else ("soft" if r["rec_soft"] else "hard")


def pct(v, q):
    return float(np.percentile(v, q)) if len(v) else float("nan")


def table(rows, title):
    print(f"\n### {title}\n")
    print("| class | QPs | method | ended (solved/closest) | it median / p99 / max | CPU ms median "
          "/ p99 / max | same-QP CPU ratio to product median / p99 | max box viol all / "
          "ended | max row viol (ended) | row viol^2 / phase-1 min (box hard) median / max "
          "(all) | LP-feasible: within 1e-6 of quadprog / ended, max diff | max diff vs "
          "product (ended) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    by = defaultdict(list)
    for r in rows:
        by[cls(r)].append(r)
    for c in ("slack", "soft", "hard"):
        rs = by.get(c, [])
        if not rs:
            continue
        it, cpu = [r["rec_it"] for r in rs], [r["rec_cpu_ms"] for r in rs]
        print(f"| {c} | {len(rs)} | product as flown (recorded: stale equilibration) | - | "
              f"{np.median(it):.0f} / {pct(it, 99):.0f} / {max(it)} | {np.median(cpu):.2f} / "
              f"{pct(cpu, 99):.2f} / {max(cpu):.2f} | - | - | - | - | - | - |")
        for m in METHODS:
            e = [r[m] for r in rs]
            it = [x["it"] for x in e]
            cpu = [x["cpu_ms"] for x in e]
            ratio = [r[m]["cpu_ms"] / r["product"]["cpu_ms"] for r in rs]
            ended = sum(x["status"] in ENDED for x in e)
            closest = sum(x["status"] == "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE" for x in e)
            ok = [x for x in e if x["status"] in ENDED]
            ls = [r[m]["row_viol_sq"] / r["phase1_box_hard"] for r in rs
                  if r["phase1_box_hard"] > 1e-12]
            dq = [x["diff_quadprog"] for x in ok if "diff_quadprog" in x]
            dp = [x.get("diff_product", 0.0) for x in ok]
            print(f"| {c} | {len(rs)} | {m} | {ended} ({closest} closest) | "
                  f"{np.median(it):.0f} / {pct(it, 99):.0f} / {max(it)} | "
                  f"{np.median(cpu):.2f} / {pct(cpu, 99):.2f} / {max(cpu):.2f} | "
                  f"{np.median(ratio):.2f} / {pct(ratio, 99):.2f} | "
                  f"{max(x['box_viol'] for x in e):.1e} / "
                  f"{max((x['box_viol'] for x in ok), default=0.0):.1e} | "
                  f"{max((x['row_viol_max'] for x in ok), default=0.0):.1e} | "
                  + (f"{np.median(ls):.3f} / {max(ls):.3f}" if ls else "-") + " | "
                  + (f"{sum(v <= 1e-6 for v in dq)} / {len(dq)}, {max(dq):.1e}" if dq else "-")
                  + " | " + (f"{max(dp, default=0.0):.1e}" if m != "product" else "-") + " |")


def main():
    path = sys.argv[1]
    rows = [json.loads(line) for line in (gzip.open(path, "rt") if path.endswith(".gz")
                                          else open(path))]
    for r in rows:      # the setting (aperture-low-N25-Qv0.05 is flown on aperture-low)
        r["setting"] = re.sub(r"-(mpc|st-mpc|st-mpc-lqr|zoro)\.npz$", "", r["file"])
    print(f"{len(rows)} recorded QPs; in flight (the product as flown, recorded): "
          f"it median {np.median([r['rec_it'] for r in rows]):.0f}, "
          f"CPU median {np.median([r['rec_cpu_ms'] for r in rows]):.2f} ms")
    table(rows, "all scenarios")
    for sc in sorted({r["setting"] for r in rows}):
        table([r for r in rows if r["setting"] == sc], sc)


if __name__ == "__main__":
    main()
