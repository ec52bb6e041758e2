"""The `flightctl` command line: sim, bench."""

from __future__ import annotations

import argparse
import json
import logging
import sys

from flightctl.config import ConfigError
from flightctl.controllers import CONTROLLER_KINDS


def _add_sim(sub) -> None:
    p = sub.add_parser("sim", help="fly one in-process SITL run and print a summary")
    p.add_argument("--scenario", required=True, help="built-in name or scenario YAML path")
    p.add_argument("--controller", default="st-mpc", choices=CONTROLLER_KINDS)
    p.add_argument("--dp", nargs=4, type=float, metavar=("GX", "GY", "GZ", "MP"),
                   help="plant parameter perturbation: CoM offset m, m, m; payload kg")
    p.add_argument("--dp-at", type=float, default=0.0, metavar="SECONDS",
                   help="apply --dp from this flight time on (default 0)")
    p.add_argument("--horizon", type=int, help="override the OCP horizon N")
    p.add_argument("--json", metavar="OUT", help="write the run record as JSON")
    p.add_argument("--log-tubes", action="store_true",
                   help="with --json: add rho_u and u_pred (K, N, 4) per cycle")
    p.set_defaults(func=_cmd_sim)


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="time the controller phases on a nominal flight")
    p.add_argument("--scenario", default="aperture")
    p.add_argument("--controllers", default=",".join(CONTROLLER_KINDS))
    p.add_argument("--horizon", type=int, default=25)
    p.add_argument("--repeat", type=int, default=3, help="flights per controller")
    p.add_argument("--json", metavar="OUT")
    p.set_defaults(func=_cmd_bench)


def _overrides(args) -> dict:
    return {"horizon": args.horizon} if getattr(args, "horizon", None) else {}


def _cmd_sim(args) -> int:
    from flightctl import load_scenario, make_controller
    from sitl.closed_loop import fly

    scenario = load_scenario(args.scenario)
    controller = make_controller(args.controller, scenario, **_overrides(args))
    result = fly(scenario, controller, dp=args.dp, dp_at_s=args.dp_at,
                 log_tubes=args.log_tubes)
    t = result.timing_ms
    print(f"{result.scenario} / {result.controller}  dp={result.dp} from t={args.dp_at} s")
    print(f"  success: {result.success}" + (f" ({result.failure_reason})"
                                            if result.failure_reason else ""))
    if result.t_pass is not None:
        print(f"  passed the aperture at t = {result.t_pass:.3f} s")
    print(f"  RMSE to reference: {result.rmse_to_reference_m:.4f} m, "
          f"state cost {result.state_cost:.1f}, input cost {result.input_cost:.2f}, "
          f"saturated {100 * result.saturated_fraction:.1f} % of rotor samples")
    print(f"  QP failures: {result.solver_failures}, capped tube radii: {result.capped_radii}")
    print(f"  feedback ms: median {t['feedback']['median']:.3f} p99 {t['feedback']['p99']:.3f}"
          f"; preparation ms: median {t['preparation']['median']:.3f} "
          f"p99 {t['preparation']['p99']:.3f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result.summary(), fh)
        print(f"  wrote {args.json}")
    return 0 if result.success else 1


def _cmd_bench(args) -> int:
    from flightctl.bench import format_table, run_benchmark

    kinds = [k.strip() for k in args.controllers.split(",") if k.strip()]
    for kind in kinds:
        if kind not in CONTROLLER_KINDS:
            raise ConfigError(f"--controllers: unknown '{kind}' (one of "
                              f"{', '.join(CONTROLLER_KINDS)})")
    report = run_benchmark(args.scenario, kinds, args.horizon, args.repeat)
    print(format_table(report))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)
        print(f"wrote {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flightctl", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_sim(sub)
    _add_bench(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"flightctl: configuration error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
