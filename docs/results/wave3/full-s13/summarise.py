"""Table V with estimation and the pair (first_sample_feedback: model, exact_sample_noise:
model_error_std): the full grids flown (summary.csv of each <track>-estimate-pair-<kind>)
and, for every controller, its maximum deviation at the grid points where adaptive
ST-MPC's grid maxima are (points*.jsonl, full-s9/screen.py). A controller's grid maximum is
at least its value at any grid point, so ST-MPC has the lowest maximum of the four adaptive
variants where its grid maximum is below every other's value at ST-MPC's own argmax.
Run from the repository root: python docs/results/wave3/full-s13/summarise.py"""
import csv
import json
from pathlib import Path

HERE = Path(__file__).parent
TRACKS = ("track-A", "track-A-yaw", "track-B", "track-B-yaw")
KINDS = ("st-mpc", "st-mpc-lqr", "zoro", "mpc")

grid = {}
for t in TRACKS:
    for k in KINDS:
        f = HERE / f"{t}-estimate-pair-{k}" / "summary.csv"
        if f.exists():
            r = next(csv.DictReader(open(f)))
            runs = {row["run"]: float(row["max_deviation_m"])
                    for row in csv.DictReader(open(f.parent / "runs.csv"))
                    if row["max_deviation_m"]}
            argmax = max(runs, key=runs.get)
            grid[t, k] = (float(r["rmse_deviation_mean"]), float(r["max_deviation"]),
                          int(r["runs"]), int(r["failures"]), argmax)
points = {}
for f in sorted(HERE.glob("points*.jsonl")):
    sc = None
    for line in open(f):
        d = json.loads(line) if line.startswith("{") else None
        if d is None:
            continue
        if "scenario" in d:
            sc = d["scenario"]
            continue
        points[sc, d["kind"], tuple(d["dp"])] = d["max"] if d["ok"] else float("inf")

print("| track | controller | full grid: RMSE mean / max [m] (argmax) | at ST-MPC's argmax [m] |")
print("|---|---|---|---|")
for t in TRACKS:
    top = grid.get((t, "st-mpc"))
    dp = None
    if top is not None:
        rows = {row["run"]: row for row in csv.DictReader(
            open(HERE / f"{t}-estimate-pair-st-mpc" / "runs.csv"))}
        r = rows[top[4]]
        dp = tuple(float(r[c]) for c in ("gx", "gy", "gz", "mp"))
    for k in KINDS:
        g = grid.get((t, k))
        gcell = (f"{g[0]:.4f} / {g[1]:.4f} ({g[4]}, {g[3]} failures of {g[2]})"
                 if g else "not flown")
        p = points.get((t, k, dp)) if dp else None
        print(f"| {t} | {k} | {gcell} | {p:.5f} |" if p is not None else
              f"| {t} | {k} | {gcell} | - |")
