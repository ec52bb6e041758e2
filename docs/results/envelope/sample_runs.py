"""Fly chosen grid points of a stored campaign with the current code; print old vs new.

Usage: python docs/results/envelope/sample_runs.py CAMPAIGN_DIR RUNS KINDS [setting=value ...]
e.g. ... docs/results/track-A nominal,g0100 st-mpc envelope=false
"""

import csv
import json
import sys

import flightctl
from flightctl.campaign.tasks import RunSpec, run_flight
from flightctl.config import replace_path

KEYS = ("success", "failure_reason", "t_pass", "samples", "rmse_to_reference_m", "state_cost",
        "input_cost")
ENVELOPE = ("min_height_m", "max_tilt_deg", "max_speed_m_s", "envelope_violations", "max_slack")


def _digits(value) -> str:
    try:
        return f"{float(value):.6g}"
    except ValueError:
        return str(value)


def main(camp: str, runs: list[str], kinds: list[str], settings: list[str]) -> None:
    ident = json.load(open(f"{camp}/campaign.json"))
    sc = flightctl.load_scenario(ident["scenario"])
    cfg = sc.controller
    for k, v in ident["set"].items():
        cfg = replace_path(cfg, k, v)
    for k, v in (a.split("=", 1) for a in settings):
        cfg = replace_path(cfg, k, v == "true" if v in ("true", "false") else float(v))
    sc = sc.with_controller(cfg)
    with open(f"{camp}/runs.csv") as fh:
        old = {(r["controller"], r["run"]): r for r in csv.DictReader(fh)}
    for kind in kinds:
        for run in runs:
            o = old[(kind, run)]
            dp = tuple(float(o[k]) for k in ("gx", "gy", "gz", "mp"))
            new = run_flight(sc, RunSpec(kind, run, int(o["index"]), dp, o["inside"] == "1"))
            new = new["row"]
            diff = {k: (_digits(o[k]), _digits(new[k])) for k in KEYS
                    if _digits(o[k]) != _digits(new[k])}
            print(kind, run, "identical to 6 digits" if not diff else diff,
                  "| envelope:", {k: new[k] for k in ENVELOPE}, flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2].split(","), sys.argv[3].split(","), sys.argv[4:])
