"""s12-start: docs/results/estimation/convergence_grid.py with the tree to fly taken from
$TREE (default: the tree this file is in), the output in this folder, and VARIANT (JSON,
controller settings, e.g. '{"estimation.mhe_start_samples": 5,
"estimation.mhe_cycle_steps": 2}') added to every flight's controller.

Convergence of the estimate over the track-A grid (issue 13, Sect. 3), not a campaign.

For each point dp of the campaign's track-A grid (5x5x3x6 over P, 450 points) and each
controller: a 3 s flight with p = p_c + dp from the start (convergence time: |m_p error|
<= 0.02 kg and |gx|, |gy| errors <= 5 mm from then on, `sitl.closed_loop.convergence_times`)
and a 6 s flight whose payload/CoM change p_c -> p_c + dp happens at 4 s (`--dp-at 4`; the
re-convergence time after it). Optionally with the SITL's odometry noise on the state the
controller gets (`--noise POS VEL QUAT RATE`, as `flightctl sitl --noise`; the estimator is
told the same noise, as the service is by its `estimate.noise_std`). In process, no latency.

One JSON line per flight into `OUT.jsonl` as it finishes (resumable: finished flights are
skipped), then `OUT.md` with median and worst over the grid.

Run:  nice -n 19 python docs/results/estimation/convergence_grid.py --out NAME [--noise ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, os.environ.get("TREE", str(HERE.parents[3])))
VARIANT = json.loads(os.environ.get("VARIANT", "{}"))

from flightctl import make_controller  # noqa: E402
from flightctl.campaign.grid import make_points  # noqa: E402
from flightctl.estimation import make_estimator  # noqa: E402
from flightctl.scenario import load_scenario  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

SCENARIO = load_scenario("track-A")
CONVERGE_WITHIN_S, RECONVERGE_WITHIN_S = 3.0, 2.0
CHANGE_AT_S = 4.0


def odometry_noise(sigma, rng):
    """As `flightctl sitl --noise`: Gaussian per component, the quaternion renormalised."""
    scale = np.repeat(np.asarray(sigma, dtype=float), [3, 3, 4, 3])

    def measure(x):
        y = x + rng.normal(0.0, 1.0, 13) * scale
        y[6:10] /= np.linalg.norm(y[6:10])
        return y
    return measure


def flight(kind, dp, duration_s, dp_at_s, noise, seed):
    sc = dataclasses.replace(SCENARIO, duration_s=duration_s)
    ctrl = make_controller(kind, sc, **{"estimation.enabled": True, **VARIANT})
    measure = None
    if noise is not None:
        cc = ctrl.scenario.controller
        ctrl.use_estimator(make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max,
                                          cc.estimation, odometry_noise_std=noise))
        measure = odometry_noise(noise, np.random.default_rng(seed))
    res = fly(sc, ctrl, dp=np.array(dp, dtype=float), dp_at_s=dp_at_s, measure=measure)
    e = res.estimation
    return {"success": res.success, "p_error": e["p_error"], "jumps": e["jumps"],
            **e["convergence"]}


def _stat(values, limit):
    if not values:
        return "- | - | 0/0"
    v = np.array([math.inf if x is None else x for x in values])

    def fmt(x):
        return "never" if not np.isfinite(x) else f"{x:.2f}"
    return f"{fmt(np.median(v))} | {fmt(v.max())} | {int((v <= limit).sum())}/{len(v)}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--controllers", default="st-mpc")
    ap.add_argument("--noise", nargs=4, type=float)
    ap.add_argument("--grid", default="5x5x3x6")
    ap.add_argument("--cases", default="from-start,change-at-4s")
    ap.add_argument("--stride", type=int, default=1,
                    help="from the start: every STRIDE-th grid point only (a sub-grid)")
    ap.add_argument("--change-stride", type=int, default=1,
                    help="change at 4 s: every CHANGE_STRIDE-th grid point only")
    args = ap.parse_args()
    grid = tuple(int(v) for v in args.grid.split("x"))
    points = make_points(SCENARIO.controller.param_deviation_max, grid)
    path = HERE / f"{args.out}.jsonl"
    done = set()
    if path.exists():
        for line in path.read_text().splitlines():
            r = json.loads(line)
            done.add((r["controller"], r["index"], r["case"]))
    kinds = args.controllers.split(",")
    stride = {"from-start": args.stride, "change-at-4s": args.change_stride}
    cases = [c for c in (("from-start", CONVERGE_WITHIN_S, 0.0),
                         ("change-at-4s", CHANGE_AT_S + 2.0, CHANGE_AT_S))
             if c[0] in args.cases.split(",")]
    with open(path, "a") as fh:
        for kind in kinds:
            for case, duration, at in cases:
                for i, dp in enumerate(points):
                    if (kind, i, case) in done or i % stride[case]:
                        continue
                    t0 = time.perf_counter()
                    r = flight(kind, dp, duration, at, args.noise, seed=i)
                    r.update(controller=kind, index=i, case=case, dp=dp.tolist(),
                             wall_s=time.perf_counter() - t0, load=os.getloadavg()[0])
                    fh.write(json.dumps(r) + "\n")
                    fh.flush()
    rows = [r for r in (json.loads(line) for line in path.read_text().splitlines())
            if r["index"] % stride[r["case"]] == 0]
    noise_args = " --noise " + " ".join(map(str, args.noise)) if args.noise else ""
    lines = [f"# Convergence over the track-A grid {args.grid} ({len(points)} points)", "",
             f"Noise: {args.noise or 'none'} (POS m, VEL m/s, QUAT, RATE rad/s, as "
             "`flightctl sitl --noise`), in process, no latency. Command: "
             f"`TREE={os.environ.get('TREE', '.')} VARIANT='{json.dumps(VARIANT)}' "
             f"nice -n 19 python docs/results/wave3/s12-start/convergence_grid_start.py "
             f"--out {args.out} --controllers {args.controllers}{noise_args} --cases "
             f"{args.cases} --stride {args.stride} --change-stride {args.change_stride}`.",
             f"Load average while flying: {min(r['load'] for r in rows):.1f}-"
             f"{max(r['load'] for r in rows):.1f}.", "",
             "Converged: |m_p error| <= 0.02 kg and |gx|, |gy| errors <= 5 mm from then on "
             "(plant's true p). Times in s: median | worst | within the target (3 s from "
             "the start, 2 s after the change at 4 s) / flights.", "",
             f"Sub-grids in grid order: every {args.stride}-th point from the start, every "
             f"{args.change_stride}-th with the change at 4 s (1 = the whole grid).", "",
             "| controller | from the start: median s | worst s | within 3 s | after the "
             "change: median s | worst s | within 2 s | failed flights |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for kind in kinds:
        a = [r for r in rows if r["controller"] == kind and r["case"] == "from-start"]
        b = [r for r in rows if r["controller"] == kind and r["case"] == "change-at-4s"]
        failed = sum(not r["success"] for r in a + b)
        lines.append(f"| {kind} | {_stat([r['t_converged_s'] for r in a], 3.0)} | "
                     f"{_stat([r['t_reconverged_s'] for r in b], 2.0)} | {failed} |")
    (HERE / f"{args.out}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
