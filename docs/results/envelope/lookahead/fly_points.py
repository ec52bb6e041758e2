"""Fly chosen Table VI grid points under controller variants, judged on the plant (issue 11,
the N = 25 aperture plan problem). One JSON line per flight, appended to --out.

    python docs/results/envelope/lookahead/fly_points.py --qv 0.02 --horizon 25 \
        --controllers st-mpc --variants "base;aperture_lookahead_s=0.2" --out X.jsonl

--points: grid indices of the full 5x5x3x6 grid (their dp is read from the pre-wave
docs/results/aperture-N25-Qv<qv>/runs.csv); default: the 14 points ST-MPC lost at 51 deg
(docs/results/wave2/tilt_diagnosis_51deg.txt). A variant is 'base' or k=v settings joined
by '+' (each a campaign --set); 'base' and 'final' fly the tree's defaults.
"""
import argparse
import csv
import json
import sys

LOST_14 = "5,196,203,208,269,273,285,292,293,299,303,334,335,337"


def parse_variant(name: str) -> dict:
    if name in ("base", "final"):   # the defaults of the tree on PYTHONPATH
        return {}
    out = {}
    for item in name.split("+"):
        k, v = item.split("=")
        out[k] = json.loads(v) if v[:1] in "0123456789-[tf" else v
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--qv", default="0.02")
    ap.add_argument("--horizon", type=int, default=25)
    ap.add_argument("--points", default=LOST_14)
    ap.add_argument("--controllers", default="st-mpc")
    ap.add_argument("--variants", default="base")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    from flightctl.campaign.command import apply_sets
    from flightctl.campaign.tasks import RunSpec, run_flight
    from flightctl.scenario import load_scenario

    grid = {r["index"]: r for r in csv.DictReader(
        open(f"docs/results/aperture-N25-Qv{args.qv}/runs.csv")) if r["controller"] == "st-mpc"}
    base = apply_sets(load_scenario("aperture"),
                      {"horizon": args.horizon, "weights.velocity": float(args.qv)})
    for name in args.variants.split(";"):
        sc = apply_sets(base, parse_variant(name))
        for kind in args.controllers.split(","):
            ok = 0
            for idx in args.points.split(","):
                r = grid[idx]
                dp = tuple(float(r[k]) for k in ("gx", "gy", "gz", "mp"))
                row = run_flight(sc, RunSpec(kind, r["run"], int(idx), dp,
                                             r["inside"] == "1"))["row"]
                ok += bool(row["success"])
                with open(args.out, "a") as log:
                    log.write(json.dumps({
                        "qv": args.qv, "horizon": args.horizon, "variant": name,
                        "controller": kind, "index": int(idx), "success": bool(row["success"]),
                        "failure_reason": row["failure_reason"], "t_pass": row["t_pass"],
                        "max_tilt_deg": round(row["max_tilt_deg"], 1),
                        "min_height_m": round(row["min_height_m"], 3)}) + "\n")
            print(f"N{args.horizon} Qv{args.qv} {kind:8s} {name:40s} {ok:3d} of "
                  f"{len(args.points.split(','))}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
