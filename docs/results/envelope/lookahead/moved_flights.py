"""Which default flights a change moves: fly built-in scenarios x controller x
(estimation off / on) x (dp = 0, dp = 0.6 dp_max (+, -, +, +)) from the source tree on
PYTHONPATH and store the true states, one .npy per flight in --out (resumable);
`--compare A B` prints the largest state difference per flight both directories hold.

    PYTHONPATH=TREE python docs/results/envelope/lookahead/moved_flights.py --out DIR_A
    python docs/results/envelope/lookahead/moved_flights.py --compare DIR_A DIR_B
"""
import argparse
import sys

import numpy as np

SCENARIOS = ("track-A,track-B,track-A-yaw,track-B-yaw,track-low,track-keep-out,dive,"
             "aperture,aperture-low,aperture-dive")
KINDS = "mpc,st-mpc,st-mpc-lqr,zoro"


def fly_all(out: str, scenarios: str, kinds: str, horizons: str, labels: str) -> None:
    import dataclasses
    from pathlib import Path

    import flightctl
    from flightctl.campaign.command import apply_sets
    from flightctl.scenario import load_scenario
    from sitl.closed_loop import fly

    Path(out).mkdir(parents=True, exist_ok=True)
    for name in scenarios.split(","):
        base = load_scenario(name)
        for N in (horizons.split(",") if name == "aperture" else ["default"]):
            sc = base if N == "default" else apply_sets(base, {"horizon": int(N)})
            dp_max = np.array(sc.controller.param_deviation_max)
            for est in (False, True):
                s = sc
                if est:
                    s = dataclasses.replace(sc, controller=dataclasses.replace(
                        sc.controller, estimation=dataclasses.replace(
                            sc.controller.estimation, enabled=True)))
                for label, dp in (("nominal", 0.0 * dp_max),
                                  ("dp", 0.6 * dp_max * np.array([1, -1, 1, 1]))):
                    if label not in labels.split(","):
                        continue
                    for kind in kinds.split(","):
                        key = f"{name}_N{N}_{kind}_est{int(est)}_{label}"
                        if (Path(out) / f"{key}.npy").exists():
                            continue
                        res = fly(s, flightctl.make_controller(kind, s), dp=dp)
                        np.save(Path(out) / f"{key}.npy", res.x)
                        print(key, res.success, res.failure_reason, flush=True)


def compare(a: str, b: str) -> None:
    from pathlib import Path

    for path in sorted(Path(a).glob("*.npy")):
        if not (Path(b) / path.name).exists():
            continue
        key = path.stem
        xa, xb = np.load(path), np.load(Path(b) / path.name)
        n = min(len(xa), len(xb))
        diff = float(np.max(np.abs(xa[:n] - xb[:n]))) if n else float("nan")
        moved = "MOVED" if diff > 1e-9 or len(xa) != len(xb) else "same"
        print(f"{key:55s} {moved:5s} max |dx| {diff:.2e} samples {len(xa)}/{len(xb)}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out")
    ap.add_argument("--compare", nargs=2)
    ap.add_argument("--scenarios", default=SCENARIOS)
    ap.add_argument("--kinds", default=KINDS)
    ap.add_argument("--horizons", default="25,35", help="the aperture's (Table VI)")
    ap.add_argument("--labels", default="nominal,dp")
    args = ap.parse_args()
    if args.compare:
        compare(*args.compare)
    else:
        fly_all(args.out, args.scenarios, args.kinds, args.horizons, args.labels)
    return 0


if __name__ == "__main__":
    sys.exit(main())
