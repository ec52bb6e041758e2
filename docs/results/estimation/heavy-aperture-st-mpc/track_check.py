"""Does model_change_iterations 2 change adaptive ST-MPC on track-A? A few corner points,
today against the setting: RMSE to the reference, deviation from the same controller's own
nominal flight (p = p_c), re-convergences.

python docs/results/estimation/heavy-aperture-st-mpc/track_check.py
"""

from __future__ import annotations

import numpy as np

from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

POINTS = [[0.04, 0.04, 0.02, 0.1], [-0.04, 0.04, -0.02, 0.1], [0.04, -0.04, 0.02, -0.1],
          [0.0, 0.0, 0.0, 0.1], [0.02, -0.02, 0.0, 0.05], [-0.04, -0.04, 0.02, -0.1]]


def main() -> None:
    sc = load_scenario("track-A")
    print("| dp | variant | success | RMSE to reference m | RMSE deviation m | max deviation m "
          "| re-convergences |")
    print("|---|---|---|---|---|---|---|")
    for variant, settings in (("today", {}), ("mc2", {"estimation.model_change_iterations": 2})):
        nominal = fly(sc, make_controller("st-mpc", sc, **{"estimation.enabled": True,
                                                           **settings}), dp=[0, 0, 0, 0])
        for dp in POINTS:
            c = make_controller("st-mpc", sc, **{"estimation.enabled": True, **settings})
            r = fly(sc, c, dp=dp)
            n = min(len(r.r), len(nominal.r))
            dev = np.linalg.norm(r.r[:n] - nominal.r[:n], axis=1)
            print(f"| {dp} | {variant} | {r.success} | {r.rmse_to_reference_m:.4f} | "
                  f"{np.sqrt(np.mean(dev**2)):.4f} | {dev.max():.4f} | "
                  f"{c.diagnostics.model_changes} |", flush=True)


if __name__ == "__main__":
    main()
