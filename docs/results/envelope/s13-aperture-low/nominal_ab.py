"""Nominal flights (dp = 0) of the built-in scenarios with the tubes index-aligned (before)
and time-aligned (after, the default), one markdown row per scenario and controller:
"before -> after" where they differ; max dr the largest position difference of the two
flights over their common samples.

Usage: python docs/results/envelope/s13-aperture-low/nominal_ab.py SCENARIOS KINDS [KEY=VALUE ...]
  e.g. aperture-low,dive,track-low,track-keep-out,aperture,aperture-dive,track-A st-mpc,zoro
  KEY=VALUE: settings of both flights (e.g. task_tubes=true, an "after" with it: give
  `task_tubes=false->true` for a setting that differs, before -> after)
"""

import sys

import numpy as np

import flightctl
from sitl.closed_loop import fly


def fields(r, c):
    e = r.envelope
    bad = ",".join(f"{k}={n}" for k, n in e["envelope_violations"].items() if n) or "none"
    return ["yes" if r.success else f"no: {r.failure_reason}",
            "-" if r.t_pass is None else f"{r.t_pass:.2f}", f"{r.rmse_to_reference_m:.4f}",
            f"{e['min_height_m']:.3f}", f"{e['max_tilt_deg']:.1f}", f"{e['max_speed_m_s']:.2f}",
            bad, str(c.diagnostics.solver_failures)]


print("| scenario | controller | success | t_p [s] | RMSE to ref [m] | min height [m] | "
      "max tilt [deg] | max speed [m/s] | outside | QP failures | max dr [m] |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
def value(text):
    return {"true": True, "false": False}.get(text, text)


before_settings, after_settings = {"tube_alignment": "index"}, {"tube_alignment": "time"}
for arg in sys.argv[3:]:
    key, text = arg.split("=", 1)
    b, _, a = text.partition("->")
    before_settings[key], after_settings[key] = value(b), value(a or b)
print(f"before: {before_settings}, after: {after_settings}\n")
for name in sys.argv[1].split(","):
    sc = flightctl.load_scenario(name)
    for kind in sys.argv[2].split(","):
        out = {}
        for align, settings in (("index", before_settings), ("time", after_settings)):
            c = flightctl.make_controller(kind, sc, **settings)
            out[align] = (fly(sc, c), c)
        (rb, cb), (ra, ca) = out["index"], out["time"]
        n = min(len(rb.r), len(ra.r))
        diff = float(np.abs(ra.r[:n] - rb.r[:n]).max())
        cells = [b if b == a else f"{b} -> {a}"
                 for b, a in zip(fields(rb, cb), fields(ra, ca), strict=True)]
        print(f"| {name} | {kind} | {' | '.join(cells)} | {diff:.2e} |", flush=True)
