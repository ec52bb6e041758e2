"""Clearance of the plant to the gap's edges at the heavy forward corner of aperture-low.

For each dp of a 2x2x3x2 neighbourhood of the two failing grid points (gx 0.018/0.02,
gy -0.018/-0.02, gz 0/0.005/0.01, m_p 0.09/0.1) and each variant, the plant's smallest
clearance a_z - |z - h_z| over its samples above the footprint (negative: in the wall; the
flight then ends at that sample), in mm, and how many pass.

Usage: python docs/results/envelope/s13-aperture-low/clearance.py [corner KEY=VALUE ...]
  `corner`: instead, the built-in `aperture` (Table VI, settings as --set, e.g. horizon=25
  weights.velocity=0.02) at the six points gx +0.02, gy +-0.02, gz -0.01/0/+0.01, m_p +0.1
  of Table VI's 3x3x3x2 sub-grid.
"""

import itertools
import sys

import numpy as np

import flightctl
from sitl.closed_loop import fly
from sitl.plant import Plant

VARIANTS = [("mpc", {}), ("zoro", {}), ("st-mpc", {"tube_alignment": "index"}),
            ("st-mpc", {"tube_alignment": "time"}),
            ("st-mpc", {"tube_alignment": "time", "task_tubes": True})]
CORNER = len(sys.argv) > 1 and sys.argv[1] == "corner"
SETTINGS = {}
for arg in sys.argv[2:]:
    key, value = arg.split("=", 1)
    SETTINGS[key] = float(value) if "." in value else int(value)
sc = flightctl.load_scenario("aperture" if CORNER else "aperture-low")
ap = sc.aperture


def clearance_mm(res) -> float:
    plant = Plant(sc.vehicle, sc.controller.dt_s, res.x[-1], np.array(res.dp))
    r = np.vstack([res.r, plant.step(res.u[-1]).x[None, 0:3]])
    over = ap.over_footprint(r[:, :2])
    return float(1e3 * (ap.half_height - np.abs(r[over, 2] - ap.center_z)).min())


points = (list(itertools.product((0.02,), (-0.02, 0.02), (-0.01, 0.0, 0.01), (0.1,)))
          if CORNER else
          list(itertools.product((0.018, 0.02), (-0.018, -0.02), (0.0, 0.005, 0.01),
                                 (0.09, 0.1))))
table = np.empty((len(points), len(VARIANTS)))
for i, dp in enumerate(points):
    for j, (kind, settings) in enumerate(VARIANTS):
        controller = flightctl.make_controller(kind, sc, **settings, **SETTINGS)
        table[i, j] = clearance_mm(fly(sc, controller, dp=np.array(dp)))
    print(dp, np.round(table[i], 1), flush=True)
names = [k + ("" if not s else " " + ",".join(f"{a}={b}" for a, b in s.items()))
         for k, s in VARIANTS]
print(f"\n{sc.name} {SETTINGS}\n\n| variant | passed (of {len(points)}) | "
      "clearance min / median / max [mm] |")
print("|---|---|---|")
for j, name in enumerate(names):
    c = table[:, j]
    print(f"| {name} | {int((c >= -1.0).sum())} | {c.min():.1f} / {np.median(c):.1f} / "
          f"{c.max():.1f} |")
