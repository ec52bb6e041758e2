"""The `flightctl` command line."""

from __future__ import annotations

import argparse
import functools
import os
import sys

from flightctl import __version__, inputs
from flightctl.cli_common import (
    INTERRUPTED_EXIT,
    add_common_options,
    add_json_option,
    configure_logging,
    human_stream,
    write_json,
)
from flightctl.config import ConfigError
from flightctl.config_cli import add_config
from flightctl.controllers import CONTROLLER_KINDS
from flightctl.viz.cli import add_replay, add_rerun_option

FINITE = inputs.number()
NON_NEGATIVE = inputs.number(0.0)
POSITIVE = inputs.number(0.0, lo_open=True)
HORIZON = inputs.number(2, 200, integer=True)


def _add_sim(sub) -> None:
    p = sub.add_parser("sim", help="fly one in-process SITL run and print a summary")
    p.add_argument("--scenario", required=True, help="built-in name or scenario YAML path")
    p.add_argument("--controller", default="st-mpc", choices=CONTROLLER_KINDS,
                   help="controller kind (default st-mpc)")
    p.add_argument("--dp", nargs=4, type=FINITE, metavar=("GX", "GY", "GZ", "MP"),
                   help="plant parameter perturbation: CoM offset m, m, m; payload kg")
    p.add_argument("--dp-at", type=NON_NEGATIVE, default=0.0, metavar="SECONDS",
                   help="apply --dp from this flight time on (default 0)")
    p.add_argument("--horizon", type=HORIZON, help="override the OCP horizon N")
    p.add_argument("--estimate", action="store_true",
                   help="estimate p = (gx, gy, gz, m_p) in flight (controller config "
                        "`estimation`); the record gains p_hat, its std and its error")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="controller setting, e.g. tube_gains=infinite-tail (repeatable)")
    add_json_option(p, "the run record (with its provenance)")
    p.add_argument("--log-tubes", action="store_true",
                   help="with --json: add rho_u and u_pred (K, N, 4) per cycle")
    p.add_argument("--ground-start", action="store_true",
                   help="a whole sortie from the ground below the start: take off, hold, "
                        "the mission, hold, land, disarm (judged by the plant's truth)")
    add_rerun_option(p)
    p.set_defaults(func=_cmd_sim)


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="time the controller phases on a nominal flight")
    p.add_argument("--scenario", default="aperture",
                   help="built-in name or scenario YAML path (default aperture)")
    p.add_argument("--controllers", default=",".join(CONTROLLER_KINDS),
                   help="comma-separated controller kinds (default: all); KIND/no-envelope, "
                        "KIND/own-stage or KIND/all-stages: the same with envelope false or "
                        "that remark3")
    p.add_argument("--horizon", type=HORIZON, default=25, help="OCP horizon N (default 25)")
    p.add_argument("--repeat", type=inputs.number(1, integer=True), default=3,
                   help="flights per controller")
    p.add_argument("--estimate", action="store_true",
                   help="also fly each controller with the parameter estimator on "
                        "(rows <kind>+estimate, its update as the estimation column)")
    p.add_argument("--tube-gains", metavar="LIST",
                   help="st-mpc and st-mpc-lqr once per tube_gains value, e.g. "
                        "paper,infinite-tail,receding (same run)")
    add_json_option(p, "the timing report (with its provenance)")
    p.add_argument("--timer-probe", type=inputs.number(0.0, 100_000.0, lo_open=True),
                   metavar="RATE_HZ",
                   help="instead: measure how late this machine wakes a RATE_HZ loop with "
                        "no work (sleeping and busy-waiting), for --probe-s seconds")
    p.add_argument("--probe-s", type=POSITIVE, default=60.0, metavar="S",
                   help="with --timer-probe: seconds per mode (default 60)")
    p.add_argument("--service-overhead", type=POSITIVE, metavar="S",
                   help="instead: fly serve + sitl on loopback for S s and report the "
                        "service's cycle work beyond the controller's, with the timer probe")
    p.add_argument("--service-config", metavar="YAML",
                   help="with --service-overhead: the service's configuration (default "
                        "config/flightctl.yaml), e.g. with realtime.sched_fifo_priority")
    p.set_defaults(func=_cmd_bench)


def _overrides(args) -> dict:
    from flightctl.campaign.command import parse_sets

    out = parse_sets(getattr(args, "set", None))
    if getattr(args, "horizon", None) is not None:
        out["horizon"] = args.horizon
    if getattr(args, "estimate", False):
        out["estimation.enabled"] = True
    return out


def _cmd_sim(args) -> int:
    from flightctl import load_scenario, make_controller
    from flightctl.provenance import provenance, scenario_settings
    from flightctl.viz.cli import make_logger
    from flightctl.viz.cli import report as report_rerun
    from sitl.closed_loop import fly

    inputs.output_file(args.json, "--json")
    scenario = load_scenario(args.scenario)
    inputs.parameter_deviation(args.dp, scenario.vehicle)
    controller = make_controller(args.controller, scenario, **_overrides(args))
    if args.ground_start:
        from sitl.sortie import main_from_args as sortie

        return sortie(args, scenario, controller)
    settings = scenario_settings(controller.scenario, controller_kind=controller.kind,
                                 dp=args.dp, dp_at_s=args.dp_at, log_tubes=args.log_tubes)
    viz = make_logger(args, controller.scenario, settings=settings,
                      queue_size=int(scenario.duration_s / controller.period_s) + 2,
                      name=f"{scenario.name}-{controller.kind}")
    if viz is not None and controller.estimator is not None:
        # the plant's p over the interval each estimate was learned from (the record's p_true)
        import numpy as np

        nominal, dp = np.array(scenario.vehicle.nominal_params), np.array(args.dp or [0.0] * 4)
        viz.true_params = lambda t: nominal + (dp if max(t - controller.period_s, 0.0)
                                               >= args.dp_at else 0.0)
    try:
        result = fly(scenario, controller, dp=args.dp, dp_at_s=args.dp_at,
                     log_tubes=args.log_tubes, on_cycle=None if viz is None else viz.on_cycle)
    finally:
        if viz is not None:
            viz.close()
    t = result.timing_ms
    out = human_stream(args)
    say = functools.partial(print, file=out)
    say(f"{result.scenario} / {result.controller}  dp={result.dp} from t={args.dp_at} s")
    say(f"  success: {result.success}" + (f" ({result.failure_reason})"
                                          if result.failure_reason else ""))
    if result.t_pass is not None:
        say(f"  passed the aperture at t = {result.t_pass:.3f} s")
    say(f"  RMSE to reference: {result.rmse_to_reference_m:.4f} m, "
        f"state cost {result.state_cost:.1f}, input cost {result.input_cost:.2f}, "
        f"saturated {100 * result.saturated_fraction:.1f} % of rotor samples")
    say(f"  QP failures: {result.solver_failures}, capped tube radii: {result.capped_radii}")
    if result.estimation is not None:
        e = result.estimation
        say("  p_hat (gx, gy, gz m; m_p kg): " + " ".join(f"{v:+.4f}" for v in e["p_hat"])
            + "  error " + " ".join(f"{v:+.4f}" for v in e["p_error"])
            + "  std " + " ".join(f"{v:.4f}" for v in e["p_std"])
            + f"  payload changes detected: {e['jumps']}")
        c = e["convergence"]
        say("  converged (|gx|, |gy| <= 5 mm, |m_p| <= 0.02 kg, and stayed): "
            + ", ".join(f"{label} {'never' if c[k] is None else f'{c[k]:.2f} s'}"
                        for label, k in (("in", "t_converged_s"),
                                         ("after the change", "t_reconverged_s"))
                        if k == "t_converged_s" or args.dp_at > 0))
    env = result.envelope
    broken = ", ".join(f"{k} {n}" for k, n in env["envelope_violations"].items() if n) or "none"
    say(f"  envelope: min height {env['min_height_m']:.3f} m, max tilt "
        f"{env['max_tilt_deg']:.1f} deg, max speed {env['max_speed_m_s']:.2f} m/s; samples "
        f"outside: {broken}; max slack {result.max_slack:.2g}")
    say(f"  feedback ms: median {t['feedback']['median']:.3f} p99 {t['feedback']['p99']:.3f}"
        f"; preparation ms: median {t['preparation']['median']:.3f} "
        f"p99 {t['preparation']['p99']:.3f}")
    report_rerun(viz, out)
    if args.json:
        write_json(args.json, {**result.summary(), "provenance": provenance(settings)})
        if args.json != "-":
            say(f"  wrote {args.json}")
    return 0 if result.success else 1


def _cmd_bench(args) -> int:
    from flightctl.bench import format_table, run_benchmark
    from flightctl.provenance import provenance

    inputs.output_file(args.json, "--json")
    out = human_stream(args)
    if args.service_overhead is not None:
        from flightctl.service.bench import format_overhead, service_overhead
        from flightctl.service.config import load_service_config

        if args.service_config is not None:
            load_service_config(args.service_config)   # a bad file: exit 2, before flying
        result = service_overhead(args.service_overhead, args.service_config)
        print(format_overhead(result), file=out)
        if args.json:
            write_json(args.json, {**result, "provenance": provenance(
                {"service_overhead_s": args.service_overhead})}, indent=1)
        return 0
    if args.service_config is not None:
        raise ConfigError("--service-config: only with --service-overhead")
    if args.timer_probe is not None:
        from flightctl.bench import timer_probe

        probe = timer_probe(args.timer_probe, args.probe_s)
        for mode, st in probe.items():
            print(f"{mode:>5} loop at {args.timer_probe:g} Hz: lateness median "
                  f"{st['median_ms']:.3f} ms, p99 {st['p99_ms']:.3f} ms, max "
                  f"{st['max_ms']:.1f} ms; {st['over_20pct_period']} of {st['samples']} "
                  f"periods late by more than 20 %", file=out)
        if args.json:
            write_json(args.json, {"timer_probe": probe, "rate_hz": args.timer_probe,
                                   "provenance": provenance({"probe_s": args.probe_s})},
                       indent=1)
        return 0
    kinds = [k.strip() for k in args.controllers.split(",") if k.strip()]
    from flightctl.bench import KIND_VARIANTS

    for kind in kinds:
        base, _, variant = kind.partition("/")
        if base not in CONTROLLER_KINDS or (variant and variant not in KIND_VARIANTS):
            raise ConfigError(f"--controllers: unknown '{kind}' (one of "
                              f"{', '.join(CONTROLLER_KINDS)}, each optionally "
                              f"/{' or /'.join(KIND_VARIANTS)})")
    tube_gains = None
    if args.tube_gains:
        from flightctl.gains import TubeGains

        allowed = [t.value for t in TubeGains]
        tube_gains = [t.strip() for t in args.tube_gains.split(",") if t.strip()]
        for tg in tube_gains:
            if tg not in allowed:
                raise ConfigError(f"--tube-gains: unknown '{tg}' (one of {', '.join(allowed)})")
    report = run_benchmark(args.scenario, kinds, args.horizon, args.repeat, tube_gains,
                           args.estimate)
    print(format_table(report), file=out)
    if args.json:
        report["provenance"] = provenance(report["_meta"].pop("settings", None))
        write_json(args.json, report, indent=1)
        if args.json != "-":
            print(f"wrote {args.json}", file=out)
    return 0


def _add_coverage(sub) -> None:
    p = sub.add_parser("coverage", help="Monte Carlo coverage of the input tubes, per stage",
                       description="Monte Carlo coverage of one cycle's input tubes by the "
                       "real input deviations (per stage).")
    p.add_argument("--scenario", required=True, help="built-in name or scenario YAML path")
    p.add_argument("--at", nargs="+", type=NON_NEGATIVE, required=True, metavar="SECONDS",
                   help="flight time(s) of the cycle whose tubes are checked")
    p.add_argument("--samples", type=inputs.number(1, integer=True), default=50,
                   help="dp in E_p, a third on its boundary (default 50)")
    p.add_argument("--controller", default="st-mpc",
                   choices=[k for k in CONTROLLER_KINDS if k != "mpc"],
                   help="controller kind with tubes (default st-mpc)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="controller setting, e.g. tube_gains=receding (repeatable)")
    p.add_argument("--seed", type=inputs.number(0, integer=True), default=0,
                   help="sample seed (default 0)")
    p.add_argument("--brief", action="store_true", help="only the summary line per time")
    add_json_option(p, "the results (with their provenance)")
    p.set_defaults(func=_cmd_coverage)


def _cmd_coverage(args) -> int:
    from flightctl import load_scenario
    from flightctl.campaign.command import parse_sets
    from flightctl.coverage import format_coverage, measure_coverage
    from flightctl.provenance import provenance

    inputs.output_file(args.json if args.json != "-" else None, "--json")
    scenario = load_scenario(args.scenario)
    overrides = parse_sets(args.set)
    out = human_stream(args)
    results = []
    for at_s in args.at:
        try:
            r = measure_coverage(scenario, args.controller, at_s, args.samples, args.seed,
                                 **overrides)
        except ValueError as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(str(exc)) from None
        print(format_coverage(r, per_stage=not args.brief), file=out, flush=True)
        results.append(r.summary())
    if args.json:
        settings = {"scenario": args.scenario, "controller": args.controller,
                    "set": overrides, "samples": args.samples, "seed": args.seed}
        write_json(args.json, {"coverage": results, "provenance": provenance(settings)},
                   indent=1)
        if args.json != "-":
            print(f"wrote {args.json}", file=out)
    return 0


def _add_serve(sub) -> None:
    p = sub.add_parser("serve", help="the onboard service: fixed-rate loop over MAVLink")
    p.add_argument("--config", default="config/flightctl.yaml", help="service YAML")
    p.add_argument("--arm", action="store_true",
                   help="arm at the first valid estimate (SITL); else wait for "
                        "MAV_CMD_COMPONENT_ARM_DISARM")
    p.add_argument("--lockstep", action="store_true",
                   help="cycle on each estimate with virtual time (tests, with sitl --lockstep)")
    p.add_argument("--duration", type=POSITIVE, metavar="S", help="stop S s after arming")
    for name, kind, hlp in (("scenario", str, "override `scenario`"),
                            ("controller", str, "override `controller`"),
                            ("horizon", int, "override `horizon`"),
                            ("rate", float, "override `rate_hz`"),
                            ("log", str, "override `log_path` (per-cycle JSON lines)"),
                            ("device", str, "override `link.device`"),
                            ("tlog", str, "override `link.tlog_path`")):
        p.add_argument(f"--{name}", type=kind, help=hlp)
    p.add_argument("--log-prediction", action="store_true", default=None,
                   help="set `log_prediction`: the cycle log also carries the prediction and "
                        "tubes, so that `flightctl replay` draws them")
    p.add_argument("--sortie", action="store_true", default=None,
                   help="set `phases.auto_sortie`: armed on the ground, take off, fly the "
                        "mission and land without commands")
    p.add_argument("--gcs", metavar="DEVICE", help="override `link.gcs_device` (a ground "
                   "station's endpoint, e.g. udpin:0.0.0.0:14550)")
    p.add_argument("--estimate", action="store_true", default=None,
                   help="set `estimation`: estimate p = (gx, gy, gz, m_p) in flight")
    p.add_argument("--odometry-noise", nargs=4, type=NON_NEGATIVE, metavar=("POS", "VEL",
                                                                           "QUAT", "RATE"),
                   help="override `estimate.noise_std`: the odometry's noise std, m, m/s, "
                        "quaternion components, rad/s (what the estimator assumes)")
    p.add_argument("--odometry-latency-ms", type=NON_NEGATIVE, metavar="MS",
                   help="override `estimate.latency_s` (in ms): the odometry's latency")
    add_rerun_option(p)
    p.set_defaults(func=_cmd_serve)


def _cmd_serve(args) -> int:
    from flightctl import load_scenario
    from flightctl.service.config import load_service_config
    from flightctl.service.loop import serve
    from flightctl.service.sinks import RerunSink
    from flightctl.viz.cli import make_logger

    cfg = load_service_config(args.config, **{
        "scenario": args.scenario, "controller": args.controller, "horizon": args.horizon,
        "rate_hz": args.rate, "log_path": args.log, "log_prediction": args.log_prediction,
        "link.device": args.device, "phases.auto_sortie": args.sortie,
        "link.gcs_device": args.gcs,
        "link.tlog_path": args.tlog, "estimation": args.estimate,
        "estimate.noise_std": None if args.odometry_noise is None else list(args.odometry_noise),
        "estimate.latency_s": (None if args.odometry_latency_ms is None
                               else args.odometry_latency_ms * 1e-3)})
    inputs.output_file(cfg.log_path, f"{args.config}: log_path")
    inputs.output_file(cfg.link.tlog_path, f"{args.config}: link.tlog_path")
    scenario = load_scenario(cfg.scenario)
    viz = make_logger(args, scenario, name="flightctl-serve", settings={"service": cfg})
    return serve(cfg, arm=args.arm, lockstep=args.lockstep, duration_s=args.duration,
                 scenario=scenario, sinks=[RerunSink(viz)] if viz is not None else [])


def _add_sitl(sub) -> None:
    p = sub.add_parser("sitl", help="the simulated vehicle behind MAVLink (UDP)")
    p.add_argument("--scenario", default="track-A",
                   help="built-in name or scenario YAML path (default track-A)")
    p.add_argument("--dp", nargs=4, type=FINITE, metavar=("GX", "GY", "GZ", "MP"),
                   help="true parameter perturbation: CoM offset m, m, m; payload kg")
    p.add_argument("--dp-at", type=NON_NEGATIVE, default=0.0, metavar="S",
                   help="apply --dp from this flight time on (default 0)")
    p.add_argument("--connect", default="udpout:127.0.0.1:14540",
                   help="link to the service (default udpout:127.0.0.1:14540)")
    p.add_argument("--rate", type=inputs.number(0.0, 10_000.0, lo_open=True), default=200.0,
                   help="odometry rate, Hz (real time)")
    p.add_argument("--control-rate", type=inputs.number(0.0, 1000.0, lo_open=True),
                   default=50.0,
                   help="lockstep: the service's rate, Hz (one plant step per command)")
    p.add_argument("--lockstep", action="store_true",
                   help="one plant step per command on virtual time (with serve --lockstep)")
    p.add_argument("--noise", nargs=4, type=NON_NEGATIVE, default=(0.0, 0.0, 0.0, 0.0),
                   metavar=("POS", "VEL", "QUAT", "RATE"),
                   help="odometry noise std: m, m/s, quaternion components, rad/s")
    p.add_argument("--latency-ms", type=NON_NEGATIVE, default=0.0,
                   help="delay every odometry message by this much, ms (default 0)")
    p.add_argument("--fault", action="append", default=[], metavar="KIND:AT:DUR[:VALUE]",
                   help="stop|freeze|attitude-stop|blackout|delay|nan|corrupt from flight time AT "
                        "for DUR s (delay: VALUE ms)")
    p.add_argument("--velocity-frame", choices=("body", "local"), default="body",
                   help="frame of ODOMETRY's velocity: body FRD (default) or local NED")
    p.add_argument("--send-arm", action="store_true",
                   help="arm the service with MAV_CMD_COMPONENT_ARM_DISARM")
    p.add_argument("--duration", type=POSITIVE, metavar="S",
                   help="flight seconds (default: the scenario's duration)")
    p.add_argument("--log", metavar="OUT", help="trajectory log, JSON lines")
    p.add_argument("--signing-key", metavar="PATH", help="sign with this key (mode 0600)")
    p.add_argument("--signing-timestamp", metavar="PATH", help="with --signing-key")
    p.add_argument("--with-serve", action="store_true",
                   help="also start `flightctl serve` on loopback, armed")
    p.add_argument("--serve-config", default="config/flightctl.yaml",
                   help="with --with-serve: the service YAML (default config/flightctl.yaml)")
    p.add_argument("--serve-log", metavar="OUT", help="with --with-serve: its cycle log")
    p.add_argument("--serve-controller", choices=CONTROLLER_KINDS,
                   help="with --with-serve: the service's controller (default: its config)")
    p.add_argument("--kill-serve-at", type=float, metavar="T",
                   help="with --with-serve: SIGKILL the service at flight time T s")
    p.add_argument("--estimate", action="store_true",
                   help="with --with-serve: the service estimates p in flight, told this "
                        "command's --noise and --latency-ms as its odometry's")
    p.add_argument("--json", metavar="OUT", help="outcome judged from the plant's true state")
    p.add_argument("--command-timeout", type=float, default=0.1, metavar="S",
                   help="command-loss failsafe after S s without a valid armed command")
    p.add_argument("--imu-noise", nargs=2, type=float, metavar=("ATT_DEG", "GYRO_RAD_S"),
                   help="autopilot IMU noise std (default 0.29 deg, 0.02 rad/s)")
    p.add_argument("--imu-bias", nargs=2, type=float, metavar=("ATT_DEG", "GYRO_RAD_S"),
                   help="IMU bias, random direction (default 0.52 deg, 0.01 rad/s)")
    p.add_argument("--baro-noise", nargs=2, type=float, metavar=("ALT_M", "CLIMB_M_S"),
                   help="barometer height/climb noise std (default 0.1 m, 0.05 m/s)")
    p.add_argument("--baro-bias", nargs=1, type=float, metavar="ALT_M",
                   help="barometer height bias, random sign (default 0.2 m)")
    p.add_argument("--seed", type=int, default=0, help="noise and bias seed")
    p.add_argument("--ground-start", action="store_true",
                   help="rest on the ground below the start; with --with-serve the service "
                        "flies a whole sortie (serve --sortie) and the flight ends once it "
                        "has landed and disarmed")
    add_rerun_option(p)  # forwarded to the service started by --with-serve
    p.set_defaults(func=_cmd_sitl)


def _cmd_sitl(args) -> int:
    from sitl.vehicle import main_from_args

    return main_from_args(args)


def _add_gcs(sub) -> None:
    p = sub.add_parser("gcs", help="a scriptable ground station: arm, take off, fly, land",
                       description="Steps in order (quote each): arm, disarm, kill (forced "
                       "disarm: the only one taken in flight), 'takeoff [H]', "
                       "mission, hold, land, 'setpoint X Y Z YAW_DEG [S]' (ENU, streamed "
                       "S s), 'waypoints SPEED X Y Z ...' (up to 5 points), 'wait PHASE "
                       "[S]', 'sleep S'. Exit 0 when every command was "
                       "accepted, 1 at the first refusal or time-out.")
    p.add_argument("steps", nargs="+", metavar="STEP",
                   help="one step, quoted with its arguments, e.g. 'takeoff 1.5'")
    p.add_argument("--connect", default="udpout:127.0.0.1:14550",
                   help="the service's ground-station endpoint (serve --gcs; default "
                        "udpout:127.0.0.1:14550)")
    p.add_argument("--target-system", type=inputs.number(1, 255, integer=True), default=1,
                   help="the service's system id (default 1)")
    p.add_argument("--target-component", type=inputs.number(1, 255, integer=True),
                   default=191, help="the service's component id (default 191)")
    p.set_defaults(func=_cmd_gcs)


def _cmd_gcs(args) -> int:
    from hw_interface.gcs import main_from_args

    return main_from_args(args)


def _add_faults(sub) -> None:
    p = sub.add_parser("faults", help="fault campaign: two-process SITL, judged by the plant",
                       description="Two-process SITL flights, one per fault kind and time, "
                       "judged from the plant's truth (resumable).")
    p.add_argument("--scenario", required=True, help="built-in name or scenario YAML path")
    p.add_argument("--controller", default="st-mpc", choices=CONTROLLER_KINDS,
                   help="the service's controller (default st-mpc)")
    p.add_argument("--faults", default="stop,freeze,attitude-stop,blackout,kill",
                   help="comma-separated: stop, freeze, attitude-stop, blackout, kill")
    p.add_argument("--times", required=True, help="comma-separated fault times, flight s")
    p.add_argument("--dp", nargs=4, type=float, metavar=("GX", "GY", "GZ", "MP"),
                   help="true parameter perturbation: CoM offset m, m, m; payload kg")
    p.add_argument("--serve-config", default="config/flightctl.yaml",
                   help="the service YAML (default config/flightctl.yaml)")
    p.add_argument("--lockstep", action="store_true",
                   help="one plant step per command (a loaded machine cannot starve a flight)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="results: DIR/runs/, runs.csv, summary.md/.csv")
    p.set_defaults(func=_cmd_faults)


def _cmd_faults(args) -> int:
    from sitl.faults import main_from_args

    return main_from_args(args)


def _add_campaign(sub) -> None:
    p = sub.add_parser("campaign", help="resumable Monte Carlo campaign (Tables V, VI)",
                       description="Monte Carlo campaign over the parameter grid (Tables V "
                                   "and VI), resumable: a re-run flies only what is missing")
    p.add_argument("--scenario", help="built-in name or scenario YAML path")
    p.add_argument("--controllers", default="mpc,st-mpc,zoro",
                   help="comma-separated controller kinds (default mpc,st-mpc,zoro)")
    p.add_argument("--grid", default="5x5x3x6", help="points per (gx, gy, gz, mp), "
                   "evenly spaced over +-dp_max (default 5x5x3x6 = 450); or inside:M, "
                   "M points uniform in the ellipsoid E_p")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=inputs.number(1, 4096, integer=True),
                       help="local processes (default: all cores)")
    where.add_argument("--dask", metavar="ADDRESS",
                       help="run on a Dask distributed scheduler, e.g. tcp://host:8786")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="controller setting for the whole campaign, e.g. horizon=35 "
                        "or weights.velocity=0.05 (repeatable)")
    p.add_argument("--estimate", action="store_true",
                   help="estimate p in flight: the same campaign as --set "
                        "estimation.enabled=true")
    p.add_argument("--out", required=True, metavar="DIR", help="campaign directory")
    p.add_argument("--show-run", metavar="INDEX",
                   help="print the stored record of one run (grid index or run name); "
                        "with --rerun, fly it again into the rerun sinks")
    add_rerun_option(p)
    p.add_argument("--combine", nargs="+", metavar="DIR",
                   help="combine aperture campaigns (one per setting) into --out")
    p.add_argument("--report-only", action="store_true",
                   help="only rewrite summary and plots from the stored runs")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("--ground-start", action="store_true",
                   help="whole sorties from the ground (sim --ground-start) per grid point: "
                        "landing success and touchdown figures in DIR/runs.csv, summary.md "
                        "(local workers only, default 1)")
    p.add_argument("--progress-interval", type=NON_NEGATIVE, default=30.0, metavar="S",
                   help="seconds between progress lines when not on a terminal")
    p.set_defaults(func=_cmd_campaign, argv=None)


def _cmd_campaign(args) -> int:
    from flightctl.campaign.command import main_from_args

    if args.estimate:
        args.set = [*args.set, "estimation.enabled=true"]
    return main_from_args(args)


class _Parser(argparse.ArgumentParser):
    """Argument errors as one line naming the option (exit 2), not the usage block."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flightctl", description="Sensitivity-Aware Tube MPC (ST-MPC) for quadrotors: "
        "simulate, benchmark, run onboard, run campaigns. `flightctl COMMAND --help` for "
        "a command's options.")
    parser.add_argument("--version", action="version", version=f"flightctl {__version__}",
                        help="print the version and exit")
    add_common_options(parser, top_level=True)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_sim(sub)
    _add_bench(sub)
    _add_coverage(sub)
    _add_serve(sub)
    _add_sitl(sub)
    _add_gcs(sub)
    _add_faults(sub)
    add_replay(sub)
    _add_campaign(sub)
    add_config(sub)
    for name, subparser in sub.choices.items():  # every subcommand, also ones added later
        add_common_options(subparser)
        if not subparser.description:
            subparser.description = next(a.help for a in sub._choices_actions
                                         if a.dest == name)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:   # a bad option (its one line is printed), --help, --version
        return exc.code if isinstance(exc.code, int) else 2
    configure_logging(args.log_level)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"flightctl: configuration error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"flightctl {args.command}: {str(exc) or 'interrupted'}", file=sys.stderr)
        return INTERRUPTED_EXIT
    except BrokenPipeError:  # `flightctl config list | head`: the reader left, not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:              # a file or socket the user named
        print(f"flightctl: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:            # a bug: one line; FLIGHTCTL_DEBUG=1 shows where
        if os.environ.get("FLIGHTCTL_DEBUG"):
            raise
        print(f"flightctl: internal error: {type(exc).__name__}: {exc} (FLIGHTCTL_DEBUG=1 "
              f"shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
