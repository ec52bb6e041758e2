"""Table VI on the 3x3x3x2 sub-grid (54 of the full grid's 450 points, every one a corner of
gx, gy, gz and the extreme payloads), the aperture row's task tubes on against off, per
setting and controller, from each folder's summary.csv and runs.csv.
Run from the repository root:  python docs/results/envelope/s12-aperture-task-tubes/summarise.py"""
import csv
from pathlib import Path

HERE = Path(__file__).parent
SETTINGS = [f"N{n}-Qv{q}" for n in (25, 35) for q in ("0.02", "0.05")]
METHODS = ("ST-MPC", "ST-MPC-LQR", "zoRO")


def summary(folder: Path) -> dict:
    return {r["method"]: r for r in csv.DictReader(open(folder / "summary.csv"))}


def failed_points(folder: Path) -> dict:
    out = {}
    for r in csv.DictReader(open(folder / "runs.csv")):
        if r["run"].startswith("g") and r["success"] not in ("True", "true", "1"):
            out.setdefault(r["controller"], []).append(r["run"])
    return out


print("| setting | method | total success off -> on [%] | P_ie off / on [%] "
      "| t_p mean off -> on [s] | failures off / on |")
print("|---|---|---|---|---|---|")
totals = {m: [0, 0, 0] for m in METHODS}
for s in SETTINGS:
    off, on = summary(HERE / f"{s}-tt-false"), summary(HERE / f"{s}-tt-true")
    for m in METHODS:
        a, b = off[m], on[m]
        fa, fb = (a.get("failures") or "0"), (b.get("failures") or "0")
        print(f"| {s} | {m} | {float(a['success_total']):.1f} -> {float(b['success_total']):.1f} "
              f"| {float(a['success_ie']):.0f} / {float(b['success_ie']):.0f} "
              f"| {float(a['tp_mean']):.3f} -> {float(b['tp_mean']):.3f} | {fa} / {fb} |")
        n = 54
        totals[m][0] += round(float(a["success_total"]) * n / 100)
        totals[m][1] += round(float(b["success_total"]) * n / 100)
        totals[m][2] += n
print()
print("| method | grid points passed over the four settings, off -> on |")
print("|---|---|")
for m, (a, b, n) in totals.items():
    print(f"| {m} | {a} -> {b} of {n} |")
