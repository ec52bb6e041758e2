"""Why Table VI (aperture, N = 25) lost success with the wave-2 defaults.

Re-flies, per controller, the grid points that succeeded in the pre-wave campaign
(docs/results/aperture-N25-Qv<Q>) and fail in the wave-2 one (docs/results/wave2/...),
under variants of the flown controller, and counts successes judged by the plant.
A variant is tokens joined by '+':
  default         the flown defaults (envelope on, tube_gains infinite-tail)
  tiltNN          the envelope's max_tilt_deg NN instead of the scenario's (plant judged at
                  NN too)
  no-envelope     envelope: false in the OCP (plant still judged by the envelope)
  no-tubes        envelope_tubes: false (the envelope rows untightened)
  paper-gains     tube_gains: paper
  own-stage       remark3: own-stage (issue 14)
  curvature       task_tube_curvature: true
  speedNN         max_speed_horizontal_m_s NN
  vspeedNN        max_speed_vertical_m_s NN
  pre-wave        envelope: false and tube_gains: paper (the pre-wave controller)
  strict          strict: true (hard state rows; an infeasible QP is a failure)
  N35             horizon 35
e.g. --variants default,tilt53,tilt53+own-stage. Run from the repository root:
  python docs/results/wave2/tilt_diagnosis.py [--limit K] [--qv 0.02]
The third session's table (points lost on the sub-grid at the physical 51 deg limit, flown
from the built-in scenario of this checkout):
  python docs/results/wave2/tilt_diagnosis.py --controllers st-mpc --base builtin \
      --now docs/results/wave2/subgrid/tilt51-Qv0.02.csv \
      --variants default,no-envelope,tilt89,no-tubes,own-stage,paper-gains,pre-wave,N35
"""
import argparse
import csv
import dataclasses
import json
import sys
from collections import Counter
from pathlib import Path

TOKENS = {
    "default": {},
    "no-envelope": {"envelope": False},
    "no-tubes": {"envelope_tubes": False},
    "paper-gains": {"tube_gains": "paper"},
    "own-stage": {"remark3": "own-stage"},
    "curvature": {"task_tube_curvature": True},
    "pre-wave": {"envelope": False, "tube_gains": "paper"},
    "strict": {"strict": True},
    "N35": {"horizon": 35},
}


def variant(base, name: str):
    """The scenario `base` under the variant `name` (tokens joined by '+')."""
    from flightctl.campaign.command import apply_sets

    sc = base
    for token in name.split("+"):
        if token.startswith("tilt"):
            env = dataclasses.replace(sc.envelope, max_tilt_deg=float(token[4:]))
            sc = dataclasses.replace(sc, envelope=env)
        elif token.startswith("speed"):
            env = dataclasses.replace(sc.envelope, max_speed_horizontal_m_s=float(token[5:]))
            sc = dataclasses.replace(sc, envelope=env)
        elif token.startswith("vspeed"):
            env = dataclasses.replace(sc.envelope, max_speed_vertical_m_s=float(token[6:]))
            sc = dataclasses.replace(sc, envelope=env)
        else:
            sc = apply_sets(sc, TOKENS[token])
    return sc


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--limit", type=int, default=0, help="points per controller (0: all)")
    ap.add_argument("--controllers", default="mpc,st-mpc")
    ap.add_argument("--variants", default="default,tilt60,no-envelope,paper-gains,pre-wave")
    ap.add_argument("--qv", default="0.02")
    ap.add_argument("--base", default="", help="campaign.json to take the scenario from, "
                    "or 'builtin' (this checkout's aperture at N = 25 and --qv; default: the "
                    "wave-2 campaign's)")
    ap.add_argument("--now", default="", help="runs.csv whose failures are re-flown "
                    "(default: the wave-2 campaign's)")
    ap.add_argument("--out", default="docs/results/wave2/tilt_diagnosis.jsonl")
    args = ap.parse_args()
    from flightctl.campaign.command import apply_sets, scenario_from_identity
    from flightctl.campaign.tasks import RunSpec, run_flight
    from flightctl.scenario import load_scenario

    old_dir = Path(f"docs/results/aperture-N25-Qv{args.qv}")
    new_dir = Path(f"docs/results/wave2/aperture-N25-Qv{args.qv}")
    old = {(r["controller"], r["index"]): r for r in csv.DictReader(open(old_dir / "runs.csv"))}
    new = list(csv.DictReader(open(args.now or new_dir / "runs.csv")))
    if args.base == "builtin":
        base = apply_sets(load_scenario("aperture"),
                          {"horizon": 25, "weights.velocity": float(args.qv)})
    else:
        base = scenario_from_identity(json.load(open(args.base or new_dir / "campaign.json")))
    changed = {c: [] for c in args.controllers.split(",")}
    names = args.variants.split(",")
    for r in new:
        o = old.get((r["controller"], r["index"]))
        if r["controller"] in changed and o and o["success"] == "1" and r["success"] == "0":
            r = {**o, "success": r["success"]}   # the grid point as the pre-wave table has it
            changed[r["controller"]].append(r)
    counts = Counter()
    with open(args.out, "a") as log:
        for kind, rows in changed.items():
            rows = rows[:args.limit] if args.limit else rows
            for r in rows:
                dp = tuple(float(r[k]) for k in ("gx", "gy", "gz", "mp"))
                for name in names:
                    row = run_flight(variant(base, name), RunSpec(
                        kind, r["run"], int(r["index"]), dp, r["inside"] == "1"))["row"]
                    ok = bool(row["success"])
                    counts[(kind, name, ok)] += 1
                    log.write(json.dumps({"qv": args.qv, "controller": kind,
                                          "index": r["index"], "variant": name,
                                          "success": ok,
                                          "failure_reason": row["failure_reason"],
                                          "max_tilt_deg": row.get("max_tilt_deg"),
                                          "t_pass": row.get("t_pass")}) + "\n")
                    log.flush()
            n = len(rows)
            for name in names:
                print(f"{kind:10s} {name:24s} {counts[(kind, name, True)]:4d} of {n} succeed",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
