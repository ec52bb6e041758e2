"""Command-line pieces for `--rerun` (any subcommand) and `flightctl replay`.

Importing this module does not import rerun; only a `--rerun` run does.
"""

from __future__ import annotations

import argparse

RERUN_HELP = ("rerun sink: 'spawn' (local viewer), 'connect [URL]' (gRPC, default "
              "rerun+http://127.0.0.1:9876/proxy), 'save FILE.rrd' or 'serve-web [PORT] "
              "[BIND]' (web viewer on PORT, default 9090, bound to 127.0.0.1 unless BIND); "
              "repeat for several")


def add_rerun_option(p: argparse.ArgumentParser) -> None:
    """`--rerun MODE [ARG]`, repeatable; `args.rerun` is a list of word lists (or None)."""
    p.add_argument("--rerun", action="append", nargs="+", metavar="SINK", help=RERUN_HELP)
    p.add_argument("--rerun-queue", type=int, metavar="FRAMES",
                   help="frames waiting for the logging thread before cycles are dropped "
                        "(default: 64 live; sim: the whole flight)")
    p.add_argument("--rerun-every", type=int, default=1, metavar="K",
                   help="log every K-th cycle only (default 1: all)")


def make_logger(args, scenario, *, queue_size: int | None = None, name: str | None = None,
                settings: dict | None = None):
    """A started `TubeLogger` for the `--rerun` options, or None when they are absent.
    Raises ConfigError for a malformed sink."""
    if not getattr(args, "rerun", None):
        return None
    from flightctl.config import ConfigError
    from flightctl.viz.logger import DEFAULT_QUEUE, TubeLogger, parse_sinks

    try:
        sinks = parse_sinks(args.rerun)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    size = args.rerun_queue or queue_size or DEFAULT_QUEUE
    if settings is None or "scenario" not in settings:
        settings = {**(settings or {}), "scenario": scenario}
    return TubeLogger(scenario, sinks, queue_size=size, name=name,
                      every=getattr(args, "rerun_every", 1) or 1, settings=settings)


def report(logger, out=None) -> None:
    """One line on what reached the rerun sinks (`out`: default standard output)."""
    if logger is not None:
        print(f"  rerun: {logger.outcome()}", file=out)


def add_replay(sub) -> None:
    p = sub.add_parser("replay", help="a service cycle log (JSON lines) as a rerun recording")
    p.add_argument("log", metavar="FILE.jsonl", help="per-cycle JSON lines (flightctl serve)")
    p.add_argument("--scenario", help="scenario of the flight (reference, aperture, bounds); "
                                      "default: the one in --config")
    p.add_argument("--config", default="config/flightctl.yaml",
                   help="service YAML whose `scenario` is used without --scenario")
    p.add_argument("--rerun", action="append", nargs="+", metavar="SINK", required=True,
                   help=RERUN_HELP)
    p.set_defaults(func=cmd_replay)


def cmd_replay(args) -> int:
    from flightctl import load_scenario
    from flightctl.config import ConfigError
    from flightctl.viz.logger import parse_sinks
    from flightctl.viz.replay import replay

    try:
        sinks = parse_sinks(args.rerun)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    name = args.scenario
    if name is None:
        from flightctl.service.config import load_service_config

        name = load_service_config(args.config).scenario
    from pathlib import Path

    from flightctl.viz.replay import log_provenance

    if not Path(args.log).is_file():
        raise ConfigError(f"{args.log}: no such file (the cycle log of `flightctl serve "
                          "--log` or `log_path`)")
    scenario = load_scenario(name)
    try:
        counts = replay(args.log, scenario, sinks, settings={
            "replayed_log": str(Path(args.log).resolve()), "scenario": scenario,
            "log_provenance": log_provenance(args.log)})
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    print(f"replay {args.log}: {counts['cycles']} cycles ({scenario.name})")
    return 0
