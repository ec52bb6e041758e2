"""ST-MPC on the 3x3x3x2 sub-grid of an envelope scenario: time-aligned (subgrid-st-mpc/S)
against the same 54 points of full-s10/S (index-aligned ST-MPC, and MPC, zoRO there) and,
where flown, index-aligned from the same code (subgrid-st-mpc-index/S).

Usage (repository root):
  python docs/results/envelope/s13-aperture-low/subgrid_compare.py dive,track-low,track-keep-out
"""
import csv
import sys
from pathlib import Path

HERE = Path(__file__).parent
FULL = HERE.parent / "full-s10"


def key(r):
    return tuple(round(float(r[k]), 6) for k in ("gx", "gy", "gz", "mp"))


def stats(rows):
    fails = [r for r in rows if r["success"] not in ("1", "True", "true")]
    bad = sum(1 for r in rows if r["envelope_violations"] not in ("", "{}"))
    reasons = {}
    for r in fails:
        reasons[r["failure_reason"]] = reasons.get(r["failure_reason"], 0) + 1
    return (f"{len(rows) - len(fails)} of {len(rows)}", bad,
            ", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) or "-")


print("| scenario | controller | passed | runs outside the envelope | failures |")
print("|---|---|---|---|---|")
for name in sys.argv[1].split(","):
    new = [r for r in csv.DictReader(open(HERE / "subgrid-st-mpc" / name / "runs.csv"))
           if r["run"].startswith("g")]
    points = {key(r) for r in new}
    old = [r for r in csv.DictReader(open(FULL / name / "runs.csv"))
           if r["run"].startswith("g") and key(r) in points]
    for kind in ("mpc", "zoro", "st-mpc"):
        rows = [r for r in old if r["controller"] == kind]
        label = kind + (" (index, full-s10)" if kind == "st-mpc" else " (full-s10)")
        print(f"| {name} | {label} | " + " | ".join(str(v) for v in stats(rows)) + " |")
    same_code = HERE / "subgrid-st-mpc-index" / name / "runs.csv"
    if same_code.exists():
        rows = [r for r in csv.DictReader(open(same_code)) if r["run"].startswith("g")]
        print(f"| {name} | st-mpc (index, 05fcb65) | "
              + " | ".join(str(v) for v in stats(rows)) + " |")
    print(f"| {name} | st-mpc (time, 05fcb65) | " + " | ".join(str(v) for v in stats(new))
          + " |")
