"""Table VI (aperture, N = 25) on a random sub-grid: the same grid points as the pre-wave
campaign (docs/results/aperture-N25-Qv<Q>/runs.csv) and the wave-2 one, flown with the
code of this checkout and the built-in `aperture` scenario, judged on the plant.

  python docs/results/wave2/subgrid.py --qv 0.02 --points 80 [--set KEY=VALUE ...]
      [--name NAME]     # flies into docs/results/wave2/subgrid/<NAME>-Qv<Q>.csv (resumable)
  python docs/results/wave2/subgrid.py --qv 0.02 --points 80 --name NAME --report

The points are the first --points of a seeded permutation of the 450 grid indices, so a
larger --points extends a smaller one. One process (`--workers 1` equivalent); run it niced.
"""
import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

CONTROLLERS = ("mpc", "st-mpc", "st-mpc-lqr", "zoro")
OUT = Path("docs/results/wave2/subgrid")
FIELDS = ("controller", "index", "inside", "success", "failure_reason", "t_pass",
          "max_tilt_deg", "max_slack", "envelope_violations")


def points(n: int) -> list[int]:
    return sorted(np.random.default_rng(0).permutation(450)[:n].tolist())


def table(path: Path, idx: set[int]) -> dict:
    """(controller, index) -> row of a runs.csv-like file, grid points in idx only."""
    if not path.exists():
        return {}
    return {(r["controller"], int(r["index"])): r for r in csv.DictReader(open(path))
            if int(r["index"]) in idx}


def report(qv: str, name: str, n: int) -> None:
    idx = set(points(n))
    cols = {"pre-wave": table(Path(f"docs/results/aperture-N25-Qv{qv}/runs.csv"), idx),
            "wave-2": table(Path(f"docs/results/wave2/aperture-N25-Qv{qv}/runs.csv"), idx),
            name: table(OUT / f"{name}-Qv{qv}.csv", idx)}
    print(f"Q_v {qv}, {n} grid points: successes (inside E_p / all), judged on the plant")
    print(f"| controller | {' | '.join(cols)} |")
    print("|---|" + "---|" * len(cols))
    for kind in CONTROLLERS:
        cells = []
        flown = [i for i in idx if (kind, i) in cols[name]]
        for rows in cols.values():
            got = [rows[(kind, i)] for i in flown if (kind, i) in rows]
            ok = sum(r["success"] in ("1", "True") for r in got)
            ins = [r for r in got if r["inside"] in ("1", "True")]
            ok_in = sum(r["success"] in ("1", "True") for r in ins)
            cells.append(f"{ok_in}/{len(ins)}, {ok}/{len(got)}")
        print(f"| {kind} | {' | '.join(cells)} |")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--qv", default="0.02")
    ap.add_argument("--points", type=int, default=80)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--name", default="head")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--report", action="store_true")
    args = ap.parse_args()
    if args.report:
        report(args.qv, args.name, args.points)
        return 0
    from flightctl.campaign.command import apply_sets, parse_sets
    from flightctl.campaign.tasks import RunSpec, run_flight
    from flightctl.scenario import load_scenario

    sets = {"horizon": 25, "weights.velocity": float(args.qv), **parse_sets(args.set)}
    scenario = apply_sets(load_scenario("aperture"), sets)
    old = list(csv.DictReader(open(f"docs/results/aperture-N25-Qv{args.qv}/runs.csv")))
    grid = {int(r["index"]): r for r in old if r["controller"] == "mpc"}
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{args.name}-Qv{args.qv}.csv"
    done = set(table(path, set(range(450))))
    new_file = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, FIELDS, extrasaction="ignore")
        if new_file:
            w.writeheader()
            (OUT / f"{args.name}-Qv{args.qv}.json").write_text(json.dumps(
                {"sets": sets, "envelope": str(scenario.envelope)}, indent=1) + "\n")
        for i in points(args.points):
            g = grid[i]
            dp = tuple(float(g[k]) for k in ("gx", "gy", "gz", "mp"))
            for kind in args.controllers.split(","):
                if (kind, i) in done:
                    continue
                row = run_flight(scenario, RunSpec(kind, g["run"], i, dp, g["inside"] == "1"))
                row = dict(row["row"], success=int(bool(row["row"]["success"])),
                           inside=int(bool(row["row"]["inside"])))
                w.writerow(row)
                f.flush()
    report(args.qv, args.name, args.points)
    return 0


if __name__ == "__main__":
    sys.exit(main())
