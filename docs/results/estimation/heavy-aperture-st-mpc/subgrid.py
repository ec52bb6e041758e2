"""Fly a sub-grid of the full-grid Table VI campaign (aperture, N = 25, Q_v = 0.02, with
estimation) with and without `estimation.model_change_iterations`.

python docs/results/estimation/heavy-aperture-st-mpc/subgrid.py OUT.jsonl [--points a,b,...]
    [--all] [--variants st-mpc-est,st-mpc-est-mc2,mpc-est] [--campaign DIR]

Points: every point of the frozen campaign with m_p = +0.1 kg (75) and as many of the
others (every 5th in grid order), read from its runs.csv (read only). Variants per point:
ST-MPC with estimation as today, ST-MPC with estimation and model_change_iterations = 2,
adaptive MPC (the honest baseline). Appends one JSON line per flight (resumable).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

CAMPAIGN = Path("docs/results/wave3/full-s7/aperture-N25-Qv0.02-estimate")
VARIANTS = {
    "st-mpc-est": ("st-mpc", {}),
    "st-mpc-est-mc2": ("st-mpc", {"estimation.model_change_iterations": 2}),
    "mpc-est": ("mpc", {}),
}


def points(campaign: Path = CAMPAIGN) -> list[dict]:
    rows = [r for r in csv.DictReader(open(campaign / "runs.csv")) if r["controller"] == "st-mpc"
            and r["run"].startswith("g")]
    rows.sort(key=lambda r: int(r["index"]))
    heavy = [r for r in rows if abs(float(r["mp"]) - 0.1) < 1e-9]
    others = [r for r in rows if abs(float(r["mp"]) - 0.1) >= 1e-9][::5][:len(heavy)]
    return heavy + others


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--points", help="comma-separated run names (default: the sub-grid)")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--all", action="store_true", help="every grid point of the campaign")
    ap.add_argument("--campaign", type=Path, default=CAMPAIGN,
                    help="the frozen campaign folder (read only) whose points and --set fly")
    ap.add_argument("--heavy-only", action="store_true", help="only its m_p = +0.1 kg points")
    args = ap.parse_args()
    campaign = args.campaign
    sel = points(campaign)
    if args.heavy_only:
        sel = [r for r in sel if abs(float(r["mp"]) - 0.1) < 1e-9]
    if args.all:
        sel = sorted((r for r in csv.DictReader(open(campaign / "runs.csv"))
                      if r["controller"] == "st-mpc" and r["run"].startswith("g")),
                     key=lambda r: int(r["index"]))
    if args.points:
        want = set(args.points.split(","))
        sel = [r for r in csv.DictReader(open(campaign / "runs.csv"))
               if r["controller"] == "st-mpc" and r["run"] in want]
    out = Path(args.out)
    done = set()
    if out.exists():
        for line in out.read_text().splitlines():
            d = json.loads(line)
            done.add((d["run"], d["variant"]))
    base = load_scenario("aperture")
    # the campaign's own --set (horizon, Q_v, estimation on)
    overrides = json.load(open(campaign / "campaign.json"))["set"]
    for r in sel:
        dp = [float(r[k]) for k in ("gx", "gy", "gz", "mp")]
        for variant in args.variants.split(","):
            if (r["run"], variant) in done:
                continue
            kind, settings = VARIANTS[variant]
            ctrl = make_controller(kind, base, **{**overrides, **settings})
            start = time.perf_counter()
            res = fly(base, ctrl, dp=dp)
            rec = {"run": r["run"], "index": int(r["index"]), "dp": dp,
                   "inside": r["inside"] == "1", "variant": variant, "success": res.success,
                   "failure": res.failure_reason, "t_pass": res.t_pass,
                   "campaign_st_mpc_success": r["success"] == "1",
                   "model_changes": ctrl.diagnostics.model_changes,
                   "relaxed_solves": ctrl.diagnostics.relaxed_solves,
                   "saturated": res.saturated_fraction, "max_slack": res.max_slack,
                   "prep_ms_p99": res.timing_ms["preparation"]["p99"],
                   "wall_s": time.perf_counter() - start,
                   "z_final": float(np.asarray(res.r)[-1, 2])}
            with open(out, "a") as f:
                f.write(json.dumps(rec) + "\n")


if __name__ == "__main__":
    main()
