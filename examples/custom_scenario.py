"""Write a scenario of your own as YAML and fly it.

    python examples/custom_scenario.py [OUT_DIR]

The scenario names a built-in vehicle and controller (see `flightctl config list`); any of
them can be a path to your own file instead (`flightctl config copy iris_sim DIR`).
"""

import sys
from pathlib import Path

import flightctl
from sitl.closed_loop import fly

SCENARIO = """\
kind: tracking
description: "A 2 m square at 1 m height, then a climb to 1.5 m"
vehicle: iris_sim
controller: tracking_sim
start: [0.0, 0.0, 1.0]
waypoints: [[0, 0, 1], [2, 0, 1], [2, 2, 1], [0, 2, 1.5]]
speed_m_s: 0.8
yaw: constant
duration_s: 9.0
"""


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    path = out / "my_square.yaml"
    path.write_text(SCENARIO)
    scenario = flightctl.load_scenario(path)       # validated: a bad key names itself
    controller = flightctl.make_controller("st-mpc", scenario)
    result = fly(scenario, controller, dp=(0.0, 0.0, 0.0, 0.1))  # 100 g unmodelled payload
    print(f"{path}: success {result.success}, RMSE {result.rmse_to_reference_m:.4f} m, "
          f"largest tube radius {controller.prediction.rho_u.max():.3f}")
    print(f"same from the shell: flightctl sim --scenario {path} --dp 0 0 0 0.1")


if __name__ == "__main__":
    main()
