"""OFFBOARD step responses, judged from the plant's truth: `python -m sitl.step_response`.

Each flight: ground start, take off to 1 m, hold at (0, 0, 1) until `STEP_AT_S`, then a
setpoint stream (10 Hz, the service's `setpoint` path of `flightctl.service.phases`, no
network) stepping one axis: x +1 m, y +1 m, z +1 m, or yaw +90 deg. From the true state:
rise time (10 % to 90 % of the step), overshoot (% of the step) and settling time (the
last entry into a band of 5 % of the step around the target, measured from the step).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from flightctl import load_scenario, make_controller
from flightctl.service.config import PhaseConfig
from flightctl.service.phases import PhaseRequest, Setpoint, yaw_of
from sitl.sortie import fly_sortie

STEP_AT_S = 6.0
OBSERVE_S = 8.0
STREAM_PERIOD_S = 0.1
BAND = 0.05
STEPS = {"x": (np.array([1.0, 0.0, 1.0]), 0.0), "y": (np.array([0.0, 1.0, 1.0]), 0.0),
         "z": (np.array([0.0, 0.0, 2.0]), 0.0), "yaw": (np.array([0.0, 0.0, 1.0]), 90.0)}
FIG5_DP = (0.02, -0.02, 0.0, 0.05)


def metrics(t: np.ndarray, y: np.ndarray, y0: float, y1: float) -> dict:
    """Rise time, overshoot and settling of the response y(t) (t from the step)."""
    step = y1 - y0
    frac = (y - y0) / step
    rise = None
    above10, above90 = np.nonzero(frac >= 0.1)[0], np.nonzero(frac >= 0.9)[0]
    if len(above10) and len(above90):
        rise = float(t[above90[0]] - t[above10[0]])
    overshoot = float(max(np.max(frac) - 1.0, 0.0) * 100.0)
    outside = np.nonzero(np.abs(frac - 1.0) > BAND)[0]
    settling = (0.0 if not len(outside) else
                None if outside[-1] == len(t) - 1 else float(t[outside[-1] + 1]))
    return {"rise_s": rise, "overshoot_pct": overshoot, "settling_s": settling}


def fly_step(kind: str, axis: str, dp=None, scenario_name: str = "track-A") -> dict:
    scenario = load_scenario(scenario_name)
    controller = make_controller(kind, scenario)
    target, yaw_deg = STEPS[axis]
    sp = Setpoint(position_enu_m=target, yaw_enu_rad=math.radians(yaw_deg))
    script = [(0.5, lambda ph, t, x: ph.request(PhaseRequest.TAKEOFF, t, x, 1.0))]
    script += [(STEP_AT_S + k * STREAM_PERIOD_S, lambda ph, t, x: ph.setpoint(sp, t))
               for k in range(int(OBSERVE_S / STREAM_PERIOD_S))]
    r = fly_sortie(scenario, controller, dp=dp, phases_cfg=PhaseConfig(),
                   script=script, duration_s=STEP_AT_S + OBSERVE_S)
    after = r.t >= STEP_AT_S - 1e-9
    t = r.t[after] - STEP_AT_S
    if axis == "yaw":
        y = np.degrees(np.unwrap([yaw_of(q) for q in r.x[after, 6:10]]))
        y0, y1 = 0.0, yaw_deg
    else:
        i = "xyz".index(axis)
        y = r.x[after, i]
        y0, y1 = (1.0 if axis == "z" else 0.0), float(target[i])
    return {"controller": kind, "axis": axis, "dp": list(dp or (0, 0, 0, 0)),
            **metrics(t, y, y0, y1), "solver_failures": r.solver_failures,
            "refusals": r.refusals}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controllers", default="mpc,st-mpc")
    p.add_argument("--json", required=True)
    args = p.parse_args()
    rows = []
    for kind in args.controllers.split(","):
        for dp in (None, FIG5_DP):
            for axis in STEPS:
                rows.append(fly_step(kind, axis, dp))
                print(json.dumps(rows[-1]), flush=True)
    with open(args.json, "w") as fh:
        json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
