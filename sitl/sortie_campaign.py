"""`flightctl campaign --ground-start`: whole sorties (`sitl.sortie`) over a parameter grid.

One nominal sortie and one per grid point (`flightctl.campaign.grid`) for each controller,
each from the ground: take off, hold, the mission, hold, land, disarm. Every finished
sortie is appended to DIR/runs.csv at once (the same command again flies only the missing
ones); DIR/summary.md gives, per controller, landing success and the plant's touchdown
figures. Not Tables V/VI: no deviation from a nominal run is computed.
"""

from __future__ import annotations

import csv
import math
import os
import time
from multiprocessing import get_context

import numpy as np

FIELDS = ("controller", "run", "index", "gx", "gy", "gz", "mp", "inside", "success",
          "failure_reason", "touchdown_vertical_m_s", "touchdown_horizontal_m_s",
          "touchdown_tilt_deg", "takeoff_overshoot_m", "mission_rmse_m", "flight_s",
          "solver_failures", "wall_s")


def _fly(task) -> dict:
    from flightctl.controllers import make_controller
    from sitl.sortie import fly_sortie

    scenario, kind, run, index, dp, inside = task
    start = time.perf_counter()
    r = fly_sortie(scenario, make_controller(kind, scenario), dp=np.array(dp))
    td = r.touchdown or {}
    nan = math.nan
    return {"controller": kind, "run": run, "index": index, "gx": dp[0], "gy": dp[1],
            "gz": dp[2], "mp": dp[3], "inside": inside, "success": r.success,
            "failure_reason": r.failure_reason or "",
            "touchdown_vertical_m_s": td.get("vertical_speed_m_s", nan),
            "touchdown_horizontal_m_s": td.get("horizontal_speed_m_s", nan),
            "touchdown_tilt_deg": td.get("tilt_deg", nan),
            "takeoff_overshoot_m": nan if r.takeoff_overshoot_m is None
            else r.takeoff_overshoot_m,
            "mission_rmse_m": nan if r.mission_rmse_m is None else r.mission_rmse_m,
            "flight_s": r.flight_time_s, "solver_failures": r.solver_failures,
            "wall_s": time.perf_counter() - start}


def tasks(scenario, kinds, grid) -> list:
    from flightctl.campaign.grid import inside_ellipsoid, make_points

    dp_max = np.array(scenario.controller.param_deviation_max)
    points = make_points(dp_max, grid)
    inside = inside_ellipsoid(points, dp_max)
    out = []
    for kind in kinds:
        out.append((scenario, kind, "nominal", -1, (0.0, 0.0, 0.0, 0.0), True))
        out += [(scenario, kind, f"g{i:04d}", i, tuple(float(v) for v in p), bool(ins))
                for i, (p, ins) in enumerate(zip(points, inside, strict=True))]
    return out


def run(scenario, kinds, grid, out_dir: str, workers: int) -> int:
    from flightctl.campaign.grid import describe_grid

    path = os.path.join(out_dir, "runs.csv")
    done = set()
    if os.path.exists(path):
        with open(path) as fh:
            done = {(r["controller"], r["run"]) for r in csv.DictReader(fh)}
    # point by point, each controller in turn: a campaign cut short has all of them
    todo = sorted((t for t in tasks(scenario, kinds, grid) if (t[1], t[2]) not in done),
                  key=lambda t: (t[3], kinds.index(t[1])))
    print(f"flightctl campaign --ground-start: {len(todo)} sorties to fly "
          f"({len(done)} in {path}), {describe_grid(grid)}", flush=True)
    new = not os.path.exists(path)
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS)
        if new:
            writer.writeheader()
        if workers > 1:
            with get_context("spawn").Pool(workers) as pool:
                for row in pool.imap_unordered(_fly, todo):
                    writer.writerow(row)
                    fh.flush()
        else:
            for task in todo:
                writer.writerow(_fly(task))
                fh.flush()
    summary = write_summary(out_dir, scenario.name, describe_grid(grid))
    print(summary)
    return 0


def write_summary(out_dir: str, scenario_name: str, grid_text: str) -> str:
    with open(os.path.join(out_dir, "runs.csv")) as fh:
        rows = list(csv.DictReader(fh))
    lines = [f"# Ground-start sorties: {scenario_name}, {grid_text} (+ nominal)", "",
             "Each sortie: ground start, take off to the start height, hold 1 s, the "
             "mission, hold 1 s, land, disarm (`flightctl sim --ground-start`). Touchdown "
             "figures are the plant's truth at first contact.", "",
             "| controller | sorties | landed | touchdown vz median / max m/s | "
             "tilt max deg | takeoff overshoot max m | mission RMSE median m |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for kind in dict.fromkeys(r["controller"] for r in rows):
        mine = [r for r in rows if r["controller"] == kind]
        landed = [r for r in mine if r["success"] == "True"]

        vz, tilt, over, rmse = (_column(mine, "touchdown_vertical_m_s"),
                                _column(mine, "touchdown_tilt_deg"),
                                _column(mine, "takeoff_overshoot_m"),
                                _column(mine, "mission_rmse_m"))
        lines.append(
            f"| {kind} | {len(mine)} | {len(landed)} ({100 * len(landed) / len(mine):.0f} %)"
            f" | {_fmt(vz, lambda a: f'{np.median(a):.3f} / {a.max():.3f}')}"
            f" | {_fmt(tilt, lambda a: f'{a.max():.2f}')}"
            f" | {_fmt(over, lambda a: f'{a.max():.3f}')}"
            f" | {_fmt(rmse, lambda a: f'{np.median(a):.4f}')} |")
    failures = [f"{r['controller']} {r['run']}: {r['failure_reason']}" for r in rows
                if r["success"] != "True"]
    if failures:
        lines += ["", "Failed: " + "; ".join(failures)]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out_dir, "summary.md"), "w") as fh:
        fh.write(text)
    return text


def _column(rows, name: str) -> np.ndarray:
    v = np.array([float(r[name]) for r in rows])
    return v[np.isfinite(v)]


def _fmt(values: np.ndarray, show) -> str:
    return "-" if not len(values) else show(values)
