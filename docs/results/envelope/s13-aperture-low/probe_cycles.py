"""Per-cycle probe of one aperture-low flight: plant state, command, whether the solve was
re-done untightened, the plan's slack per limit, the next QP's largest input radius, capped
radii, the plan's lowest z over the footprint and the solved QP's largest task tube per row.

Usage: python docs/results/envelope/s13-aperture-low/probe_cycles.py KIND DP [KEY=VALUE ...]
  KIND st-mpc | mpc | zoro | st-mpc-lqr; DP gx,gy,gz,mp, e.g. 0.02,-0.02,0,0.1 (g0371,
  the numbers of the README's "Why" section); KEY=VALUE controller settings.
"""

import sys

import numpy as np

from flightctl.controllers import make_controller
from flightctl.envelope import tilt_deg
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly


def setting(text: str):
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


kind = sys.argv[1]
dp = np.array([float(v) for v in sys.argv[2].split(",")])
settings = {k: setting(v) for k, v in (a.split("=", 1) for a in sys.argv[3:])}
sc = load_scenario("aperture-low")
controller = make_controller(kind, sc, **settings)


def on_cycle(t, x, u, c):
    p = c.prediction
    over = sc.aperture.over_footprint(p.x[:, :2])
    z_gap = p.x[over, 2].min() if over.any() else float("nan")
    tubes = ({label: round(float(p.rho_h[:, i].max()), 3)
              for i, label in enumerate(p.row_labels)} if p.rho_h is not None else None)
    slack = None if p.slack is None else np.round(p.slack, 4).tolist()
    print(f"{t:.2f} x={x[0]:.3f} z={x[2]:.3f} vx={x[3]:.2f} vz={x[5]:.2f} "
          f"tilt={float(tilt_deg(x[6:10])):4.1f} untightened={int(c.rti.last_solve_relaxed)} "
          f"slack={slack} rho_u_max={p.rho_u.max():.3f} capped={p.capped_radii} "
          f"plan_z_over_gap={z_gap:.3f} rho_h_max={tubes} u={np.round(u, 3).tolist()}")


res = fly(sc, controller, dp=dp, on_cycle=on_cycle)
print(kind, settings, "success", res.success, res.failure_reason, "t_pass", res.t_pass)
