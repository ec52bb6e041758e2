"""Fly two controllers on the same perturbed plant from Python and compare them.

    python examples/compare_controllers.py [--scenario track-A] [--dp GX GY GZ MP]

The plant's true CoM offset and payload differ from the model by dp; both controllers use
the nominal model. Prints success, RMSE to the reference, input cost and cycle times.
"""

import argparse

import flightctl
from sitl.closed_loop import fly


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="track-A", help="built-in name or YAML path")
    ap.add_argument("--controllers", default="mpc,st-mpc", help="comma-separated kinds")
    ap.add_argument("--dp", nargs=4, type=float, default=(0.02, -0.02, 0.0, 0.05),
                    metavar=("GX", "GY", "GZ", "MP"), help="CoM offset m, m, m; payload kg")
    args = ap.parse_args()

    scenario = flightctl.load_scenario(args.scenario)
    print(f"{scenario.name}, dp = {args.dp}")
    print(f"{'controller':>10} {'success':>8} {'RMSE [m]':>9} {'input cost':>10} "
          f"{'cycle median [ms]':>18}")
    for kind in args.controllers.split(","):
        controller = flightctl.make_controller(kind, scenario)
        result = fly(scenario, controller, dp=args.dp)
        cycle = result.timing_ms["feedback"]["median"] + result.timing_ms["preparation"]["median"]
        print(f"{kind:>10} {str(result.success):>8} {result.rmse_to_reference_m:9.4f} "
              f"{result.input_cost:10.2f} {cycle:18.2f}")


if __name__ == "__main__":
    main()
