"""Table V on the coarse track-A grid (3x3x3x3, 81 points) for the eight variants, ST-MPC
with and without the initial tube iterations: README.md's table from the campaigns'
runs.csv here; the non-adaptive MPC, ST-MPC-LQR and zoRO (which this change does not
touch) from the coarse-grid campaigns of docs/results/wave3/tube-gains/track-A (flown
from 81f337b; not re-flown at this commit), and that folder's ST-MPC own-stage row.

Run:  python docs/results/estimation/initial-tubes/compare.py
"""

from __future__ import annotations

import csv
from pathlib import Path

HERE = Path(__file__).resolve().parent
WAVE3 = HERE.parents[1] / "wave3" / "tube-gains" / "track-A"
ROWS = [  # label, folder, controller
    ("adaptive ST-MPC", HERE / "track-A-3x3x3x3-estimate", "st-mpc"),
    ("adaptive ST-MPC, L1-L4 only (before)", HERE / "track-A-3x3x3x3-estimate-iter0", "st-mpc"),
    ("adaptive ST-MPC-LQR", HERE / "track-A-3x3x3x3-estimate", "st-mpc-lqr"),
    ("adaptive zoRO", HERE / "track-A-3x3x3x3-estimate", "zoro"),
    ("adaptive MPC", HERE / "track-A-3x3x3x3-estimate", "mpc"),
    ("ST-MPC", HERE / "track-A-3x3x3x3", "st-mpc"),
    ("ST-MPC, L1-L4 only (before)", HERE / "track-A-3x3x3x3-iter0", "st-mpc"),
    ("ST-MPC (wave3, 81f337b)", WAVE3 / "own-stage", "st-mpc"),
    ("ST-MPC-LQR (wave3, 81f337b)", WAVE3 / "lqr-infinite-tail", "st-mpc-lqr"),
    ("zoRO (wave3, 81f337b)", WAVE3 / "baselines-zoro", "zoro"),
    ("MPC (wave3, 81f337b)", WAVE3 / "mpc", "mpc"),
]


def rows(folder: Path, controller: str) -> list[dict]:
    path = folder / "runs.csv"
    if not path.exists():
        return []
    with path.open() as f:
        return [r for r in csv.DictReader(f) if r["controller"] == controller]


def line(label: str, runs: list[dict]) -> str:
    grid = [r for r in runs if int(r["index"]) >= 0]
    nominal = [r for r in runs if r["run"] == "nominal"]
    if not grid:
        return f"| {label} | not flown | | | | |"
    rmse = [float(r["rmse_deviation_m"]) for r in grid]
    worst = max(grid, key=lambda r: float(r["max_deviation_m"]))
    failed = sum(r["success"] != "1" for r in grid)
    nom = f"{float(nominal[0]['rmse_to_reference_m']):.4f}" if nominal else "-"
    return (f"| {label} | {sum(rmse) / len(rmse):.4f} | {float(worst['max_deviation_m']):.4f}"
            f" (g{int(worst['index'])}) | {nom} | {failed}/{len(grid)} |")


def table() -> str:
    out = ["| variant | RMSE deviation mean [m] | max deviation [m] (grid point) | "
           "nominal RMSE [m] | failed |", "|---|---|---|---|---|"]
    out += [line(label, rows(folder, kind)) for label, folder, kind in ROWS]
    return "\n".join(out)


if __name__ == "__main__":
    print(table())
