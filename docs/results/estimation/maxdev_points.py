"""Where adaptive track-A's maximum deviation arises (issue 13, Sect. 3: the lowest maximum
deviation of the eight variants), on the grid points where it is largest.

The full-grid campaign (docs/results/wave2/track-A-estimate) has every adaptive
controller's maximum deviation at grid point 377, dp = (0.04, -0.04, 0.02, 0.1) (the box
corner), then 371, 365, 376, 449, 370, 443. This flies those points, at the current
defaults, with each controller kind with estimation on, ST-MPC and ST-MPC-LQR without,
and variants that separate the causes:

* `L1-L4 only`: ST-MPC with `initial_tube_iterations: 0`, the first QP as the paper's
  Alg. 1 prepares it (the default before this table);
* `+ initial iterations`: ST-MPC-LQR and zoRO given ST-MPC's initial tube iterations
  (`Controller._converge_tubes`, which only ST-MPC runs), to show what they would do;
* `L1-L4, first gains without inequalities`: ST-MPC L1-L4 only, but the gains of L2
  (the first QP's tubes) from the KKT system without inequalities, as ST-MPC-LQR's;
  `later gains without inequalities` the other way round (every later cycle's): which
  cycle's active set makes the difference;
* `oracle`: the estimator starts at the true p with a tiny covariance (the best any
  estimator could do: what is left is the plant with that payload);
* `model-R`: `innovation_std` at the in-process sim's real one-step prediction error
  (1e-7 m, 1e-6 m/s, 1e-7, 1e-6 rad/s: about 3x the largest measured RMS), so the
  estimate is exact after its first sample;
* `fixed-W`: adaptive prediction model but the tubes kept at the prior box W_0.

The deviation is measured against each variant's own nominal flight (dp = 0), as the
campaign does, with the time of the maximum. One JSON line per flight into
maxdev_points.jsonl (resumable), then maxdev_points.md. The figures of the defaults
before own-stage (remark3 all-stages, random_walk 1e-4/1e-3, no initial iterations) are
in maxdev_points_pre_ownstage.{jsonl,md}.

Run:  nice -n 19 python docs/results/estimation/maxdev_points.py  [--table: only the table]
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

from flightctl import make_controller  # noqa: E402
from flightctl.campaign.grid import make_grid  # noqa: E402
from flightctl.gains import ActiveSet  # noqa: E402
from flightctl.scenario import load_scenario  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

SCENARIO = load_scenario("track-A")
POINTS = (377, 371, 365, 376, 449, 370, 443)
OUT = HERE / "maxdev_points.jsonl"
MODEL_R = (1e-7, 1e-6, 1e-7, 1e-6)
VARIANTS = {   # label: (kind, estimation on, overrides, how)
    "MPC": ("mpc", True, {}, None), "ST-MPC": ("st-mpc", True, {}, None),
    "zoRO": ("zoro", True, {}, None), "ST-MPC-LQR": ("st-mpc-lqr", True, {}, None),
    "ST-MPC L1-L4 only": ("st-mpc", True, {"initial_tube_iterations": 0}, None),
    "ST-MPC L1-L4, first gains without inequalities":
        ("st-mpc", True, {"initial_tube_iterations": 0}, "lqr-first"),
    "ST-MPC L1-L4, later gains without inequalities":
        ("st-mpc", True, {"initial_tube_iterations": 0}, "lqr-later"),
    "ST-MPC-LQR + initial iterations": ("st-mpc-lqr", True, {}, "iterations"),
    "zoRO + initial iterations": ("zoro", True, {}, "iterations"),
    "ST-MPC non-adaptive": ("st-mpc", False, {}, None),
    "ST-MPC-LQR non-adaptive": ("st-mpc-lqr", False, {}, None),
    "ST-MPC oracle": ("st-mpc", True, {}, "oracle"),
    "ST-MPC model-R": ("st-mpc", True, {"estimation.innovation_std": MODEL_R}, None),
    "ST-MPC fixed-W": ("st-mpc", True, {}, "fixed-W"),
}


def controller(label, dp):
    kind, on, overrides, how = VARIANTS[label]
    ctrl = make_controller(kind, SCENARIO, **{"estimation.enabled": on, **overrides})
    if how == "oracle" and dp is not None:
        est = ctrl.estimator
        est.reset(np.array(SCENARIO.vehicle.nominal_params) + dp)
        est.covariance = np.diag((1e-3 * np.array(SCENARIO.controller.param_deviation_max))**2)
        ctrl.use_estimator(est)
    if how in ("lqr-first", "lqr-later"):
        active_set = ctrl.active_set

        def some_without(qp, sol, tightened_too=False, ctrl=ctrl):
            first = ctrl.diagnostics.cycles == 0      # L2: before the first feedback
            if first == (how == "lqr-first"):
                return ActiveSet.empty(ctrl.N)
            return active_set(qp, sol, tightened_too)
        ctrl.active_set = some_without
    if how == "iterations":
        initialize = ctrl.initialize

        def with_iterations(x0, t0, max_iter=50, deadline=None, ctrl=ctrl):
            initialize(x0, t0, max_iter, deadline)
            ctrl._converge_tubes(x0, deadline)
        ctrl.initialize = with_iterations
    if how == "fixed-W":
        apply, prior_factor = ctrl._apply_estimate, np.diag(ctrl.param_weight) ** 0.5

        def model_only(apply=apply, ctrl=ctrl):
            apply()
            ctrl.param_factor = prior_factor.copy()   # W = W_0: the tubes of the prior box
        ctrl._apply_estimate = model_only
        model_only()
    return ctrl


def deviation(nominal, run):
    n = min(len(nominal.r), len(run.r))
    dev = np.linalg.norm(np.asarray(run.r)[:n] - np.asarray(nominal.r)[:n], axis=1)
    t = np.asarray(run.t)[:n]
    k = int(np.argmax(dev))
    return float(dev.max()), float(t[k]), float(np.sqrt(np.mean(dev**2)))


def main():
    if "--table" not in sys.argv:
        fly_all()
    table()


def fly_all():
    done = set()
    if OUT.exists():
        done = {(r["variant"], r["point"]) for r in map(json.loads, OUT.read_text().splitlines())}
    grid = make_grid(SCENARIO.controller.param_deviation_max)
    nominal = {}
    for label in VARIANTS:
        for index in POINTS:
            if (label, index) in done:
                continue
            if label not in nominal:
                nominal[label] = fly(SCENARIO, controller(label, None))
            dp = grid[index]
            run = fly(SCENARIO, controller(label, dp), dp=dp)
            worst, at, rmse = deviation(nominal[label], run)
            row = {"variant": label, "point": index, "dp": dp.tolist(), "max_deviation_m": worst,
                   "t_max_s": at, "rmse_deviation_m": rmse, "success": bool(run.success),
                   "max_tilt_deg": run.envelope.get("max_tilt_deg"),
                   "load": os.getloadavg()[0]}
            with OUT.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(row, flush=True)


def table():
    """maxdev_points.md from the flights in maxdev_points.jsonl (`--table`: only this)."""
    rows = [json.loads(line) for line in OUT.read_text().splitlines()]
    lines = ["# Maximum deviation on the worst track-A grid points (adaptive)", "",
             "Command: `nice -n 19 python docs/results/estimation/maxdev_points.py` (see its "
             "docstring). Current defaults (remark3 own-stage, initial_tube_iterations 2, "
             "random_walk 1e-6/1e-5); deviation against each variant's own nominal flight; "
             "the time of the maximum in brackets. Before own-stage: "
             "`maxdev_points_pre_ownstage.md`.", "",
             "| variant | " + " | ".join(f"g{p:04d}" for p in POINTS) + " | worst |",
             "| --- " * (len(POINTS) + 2) + "|"]
    for label in VARIANTS:
        by = {r["point"]: r for r in rows if r["variant"] == label}
        if not by:
            continue
        cells = [f"{by[p]['max_deviation_m']:.4f} ({by[p]['t_max_s']:.2f} s)" if p in by else "-"
                 for p in POINTS]
        lines.append(f"| {label} | " + " | ".join(cells)
                     + f" | {max(r['max_deviation_m'] for r in by.values()):.4f} |")
    (HERE / "maxdev_points.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
