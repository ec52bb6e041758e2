"""Why Table VI (aperture, N = 25, Q_v = 0.02) lost success with the wave-2 defaults.

Re-flies, for MPC and ST-MPC, every grid point that succeeded in the pre-wave campaign
(docs/results/aperture-N25-Qv0.02) and fails in the wave-2 one (docs/results/wave2/...),
under variants of the flown controller, and counts successes judged by the plant:
  default         the wave-2 defaults (envelope on, tube_gains infinite-tail)
  tilt60          the envelope's max_tilt_deg 60 instead of 45 (plant judged at 60 too)
  no-envelope     envelope: false in the OCP (plant still judged at 45 degrees)
  paper-gains     tube_gains: paper
  pre-wave        envelope: false and tube_gains: paper (the pre-wave controller)
Run from the repository root:  python docs/results/wave2/tilt_diagnosis.py [--limit K]
"""
import argparse
import csv
import dataclasses
import json
import sys
from collections import Counter
from pathlib import Path

VARIANTS = {
    "default": ({}, None),
    "tilt60": ({}, 60.0),
    "no-envelope": ({"envelope": False}, None),
    "paper-gains": ({"tube_gains": "paper"}, None),
    "pre-wave": ({"envelope": False, "tube_gains": "paper"}, None),
}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--limit", type=int, default=0, help="points per controller (0: all)")
    ap.add_argument("--controllers", default="mpc,st-mpc")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--out", default="docs/results/wave2/tilt_diagnosis.jsonl")
    args = ap.parse_args()
    from flightctl.campaign.command import apply_sets, scenario_from_identity
    from flightctl.campaign.tasks import RunSpec, run_flight

    old_dir = Path("docs/results/aperture-N25-Qv0.02")
    new_dir = Path("docs/results/wave2/aperture-N25-Qv0.02")
    old = {(r["controller"], r["index"]): r for r in csv.DictReader(open(old_dir / "runs.csv"))}
    new = [r for r in csv.DictReader(open(new_dir / "runs.csv"))]
    base = scenario_from_identity(json.load(open(new_dir / "campaign.json")))
    changed = {c: [] for c in args.controllers.split(",")}
    variants = {k: VARIANTS[k] for k in args.variants.split(",")}
    for r in new:
        o = old.get((r["controller"], r["index"]))
        if r["controller"] in changed and o and o["success"] == "1" and r["success"] == "0":
            changed[r["controller"]].append(r)
    counts = Counter()
    with open(args.out, "a") as log:
        for kind, rows in changed.items():
            rows = rows[:args.limit] if args.limit else rows
            for r in rows:
                dp = tuple(float(r[k]) for k in ("gx", "gy", "gz", "mp"))
                for name, (sets, tilt) in variants.items():
                    sc = apply_sets(base, sets)
                    if tilt is not None:
                        sc = dataclasses.replace(
                            sc, envelope=dataclasses.replace(sc.envelope, max_tilt_deg=tilt))
                    row = run_flight(sc, RunSpec(kind, r["run"], int(r["index"]), dp,
                                                 r["inside"] == "1"))["row"]
                    ok = bool(row["success"])
                    counts[(kind, name, ok)] += 1
                    log.write(json.dumps({"controller": kind, "index": r["index"],
                                          "variant": name, "success": ok,
                                          "failure_reason": row["failure_reason"],
                                          "max_tilt_deg": row.get("max_tilt_deg")}) + "\n")
                    log.flush()
            n = len(rows)
            for name in variants:
                print(f"{kind:7s} {name:12s} {counts[(kind, name, True)]:4d} of {n} succeed",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
