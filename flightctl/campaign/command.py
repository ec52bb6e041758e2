"""`flightctl campaign`: argument handling around execution, tables and plots."""

from __future__ import annotations

import os
import shlex
import sys

from flightctl.config import ConfigError


def parse_sets(items) -> dict:
    """['horizon=35', 'weights.velocity=0.05'] -> {'horizon': 35, 'weights.velocity': 0.05}."""
    import yaml

    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set: expected key=value, got '{item}'")
        out[key.strip()] = yaml.safe_load(value)
    return out


def apply_sets(scenario, overrides: dict):
    from flightctl.config import replace_path

    cfg = scenario.controller
    for key, value in overrides.items():
        cfg = replace_path(cfg, key, value, where="--set ")
    return scenario.with_controller(cfg)


def scenario_from_identity(ident: dict):
    """The campaign's scenario exactly as it was flown (settings after --set included),
    rebuilt from campaign.json, so the scenario file need not be at hand or unchanged."""
    import numpy as np

    from flightctl.config import ControllerConfig, EnvelopeConfig, VehicleConfig, from_mapping
    from flightctl.scenario import Aperture, Scenario

    d = dict(ident["resolved_scenario"])
    where = "campaign.json: resolved_scenario."
    d["vehicle"] = from_mapping(VehicleConfig, d["vehicle"], f"{where}vehicle.")
    d["controller"] = from_mapping(ControllerConfig, d["controller"], f"{where}controller.")
    if d.get("aperture") is not None:
        d["aperture"] = from_mapping(Aperture, d["aperture"], f"{where}aperture.")
    if d.get("envelope") is not None:  # campaigns from before issue 11 have none: defaults
        d["envelope"] = from_mapping(EnvelopeConfig, d["envelope"], f"{where}envelope.")
    for key in ("start", "waypoints", "goal"):
        if d.get(key) is not None:
            d[key] = np.array(d[key], dtype=float)
    return Scenario(**d)


def _refly_with_rerun(args, ident: dict, rows) -> int:
    """Fly the chosen runs again (deterministic: the same flight) into the --rerun sinks."""
    from flightctl import make_controller
    from flightctl.viz.cli import make_logger, report
    from sitl.closed_loop import fly

    scenario = scenario_from_identity(ident)
    for r in rows:
        dp = [float(r[k]) for k in ("gx", "gy", "gz", "mp")]
        controller = make_controller(r["controller"], scenario)
        viz = make_logger(args, scenario, queue_size=int(scenario.duration_s
                                                         / controller.period_s) + 2,
                          name=f"{scenario.name}-{r['controller']}-{r['run']}")
        try:
            result = fly(scenario, controller, dp=dp, on_cycle=viz.on_cycle)
        finally:
            viz.close()
        print(f"re-flown {r['controller']} {r['run']} dp={dp}: success {result.success}"
              + (f" ({result.failure_reason})" if result.failure_reason else ""))
        report(viz)
    return 0


def lock_folder(out: str):
    """Hold an exclusive lock on campaign folder `out` while this process writes it; a
    second campaign into the same folder is refused (it would fly every run twice). The
    lock is the kernel's (flock), so it goes with the process, however it ends."""
    import fcntl

    os.makedirs(out, exist_ok=True)
    fh = open(os.path.join(out, ".lock"), "a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().strip() or "?"
        fh.close()
        raise ConfigError(f"--out {out}: another campaign (pid {holder}) is writing this "
                          f"folder; wait for it or choose another --out") from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    return fh


def main_from_args(args) -> int:
    from flightctl.inputs import output_dir

    if args.show_run is not None:
        return _main(args)
    output_dir(args.out, "--out")
    lock = lock_folder(args.out)
    try:
        return _main(args)
    finally:
        lock.close()


def _main(args) -> int:
    from flightctl.campaign.store import CampaignStore, IdentityMismatch

    if args.combine:
        from flightctl.campaign.plots import plot_success
        from flightctl.campaign.tables import write_combined_aperture, write_combined_tracking

        missing = [d for d in args.combine if not CampaignStore(d).identity_path.exists()]
        for d in missing:
            print(f"flightctl campaign: --combine: {d} holds no campaign, left out",
                  file=sys.stderr)
        args.combine = [d for d in args.combine if d not in missing]
        if not args.combine:
            raise ConfigError("--combine: none of the directories holds a campaign")
        kinds = {CampaignStore(d).load_identity()["resolved_scenario"]["kind"]
                 for d in args.combine}
        if len(kinds) != 1:
            raise ConfigError("--combine: give only tracking or only aperture campaigns")
        if kinds == {"tracking"}:
            write_combined_tracking(args.combine, args.out)
            print(open(os.path.join(args.out, "summary.md")).read())
            return 0
        per_setting = write_combined_aperture(args.combine, args.out)
        plot_success(per_setting, os.path.join(args.out, "success_rates.png"),
                     "Aperture: success rates per setting")
        print(open(os.path.join(args.out, "summary.md")).read())
        return 0
    if args.show_run is not None:
        store = CampaignStore(args.out)
        rows = [r for r in store.rows()
                if r["run"] == args.show_run or str(r["index"]) == args.show_run]
        if not rows:
            print(f"flightctl campaign: no run '{args.show_run}' in {args.out}",
                  file=sys.stderr)
            return 1
        for r in rows:
            print(" ".join(f"{k}={v}" for k, v in r.items()))
        if getattr(args, "rerun", None):
            if args.controllers:
                rows = [r for r in rows if r["controller"] in args.controllers.split(",")]
            if len(rows) != 1:
                raise ConfigError(f"--show-run with --rerun flies one run: choose one of "
                                  f"{sorted(r['controller'] for r in rows)} with --controllers")
            return _refly_with_rerun(args, store.load_identity(), rows)
        return 0
    if not args.scenario:
        raise ConfigError("--scenario is required (unless --combine or --show-run)")

    from flightctl import CONTROLLER_KINDS, load_scenario
    from flightctl.campaign.grid import parse_grid

    kinds = [k.strip() for k in args.controllers.split(",") if k.strip()]
    for kind in kinds:
        if kind not in CONTROLLER_KINDS:
            raise ConfigError(f"--controllers: unknown '{kind}' (one of "
                              f"{', '.join(CONTROLLER_KINDS)})")
    if len(set(kinds)) != len(kinds) or not kinds:
        raise ConfigError("--controllers: give each controller once")
    try:
        grid = parse_grid(args.grid)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    overrides = parse_sets(args.set)
    scenario = apply_sets(load_scenario(args.scenario), overrides)
    if getattr(args, "ground_start", False):
        from sitl.sortie_campaign import run as run_sorties  # whole sorties (issue 15)

        return run_sorties(scenario, kinds, grid, args.out, args.workers or 1)
    command = "flightctl " + shlex.join(sys.argv[1:] if args.argv is None else args.argv)

    if not args.report_only:
        from flightctl.campaign.execution import DaskCluster, LocalPool, run_campaign

        if args.dask:
            backend = DaskCluster(args.dask)
        else:
            backend = LocalPool(args.workers or os.cpu_count() or 1)
        try:
            record = run_campaign(scenario, kinds, grid, args.out, overrides, backend,
                                  command=command,
                                  progress_interval_s=args.progress_interval)
        except IdentityMismatch as exc:
            backend.close(cancel=True)
            print(f"flightctl campaign: {exc}", file=sys.stderr)
            return 2
        backend.close()
        if record["runs_executed"]:
            print(f"campaign: {record['runs_executed']} runs in {record['wall_s']:.1f} s, "
                  f"{record['runs_per_s_per_core']:.3f} runs/s/core "
                  f"({record['cores']} cores)")
        errors = record["task_errors"]
    else:
        errors = 0
    from flightctl.campaign.plots import write_plots
    from flightctl.campaign.tables import write_summary

    if not args.no_plots:
        write_plots(args.out)
    summary = write_summary(args.out)
    print(summary["markdown"])
    return 1 if errors else 0
