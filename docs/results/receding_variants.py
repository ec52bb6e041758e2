"""`tube_gains: receding` against the simplest receding gain, F_{k|k} for every stage
(issue 14's first suggestion): coverage of both on the same cycles. A patch of this script
only; one JSON line per measurement:

    python docs/results/receding_variants.py [--samples 30]

`receding` gives stage i the one-step gain of its own linearisation and active set against
the full-horizon cost-to-go P_1 (stage 0: F_{k|k} exactly); `f00` copies F_{k|k}, and with
it stage 0's linearisation and saturated rotors, to every stage.
"""

import argparse
import json

import numpy as np

from flightctl import controllers, load_scenario
from flightctl.coverage import measure_coverage
from flightctl.gains import TubeGains, stage_gains

CASES = (("track-A", 2.0, {}), ("track-B", 4.0, {}), ("track-B-yaw", 6.0, {}),
         ("aperture", 0.3, {"horizon": 25, "weights.velocity": 0.05}))


def f00_gains(setting, route, problem, kernel=None):
    gains = stage_gains(TubeGains.PAPER, route, problem, kernel)
    return np.broadcast_to(gains[0], gains.shape).copy()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=30)
    args = ap.parse_args()
    for variant in ("receding", "f00"):
        controllers.stage_gains = f00_gains if variant == "f00" else stage_gains
        for name, at_s, ov in CASES:
            r = measure_coverage(load_scenario(name), "st-mpc", at_s, args.samples,
                                 nominal_rmse=False, tube_gains="receding", **ov)
            print(json.dumps({"variant": variant, "scenario": name, "at_s": at_s,
                              "samples": r.samples, "failed": r.failed, "whole": r.overall,
                              "head": r.head, "tail": r.tail,
                              "worst_stage": float(r.per_stage[1:].min()),
                              "rho_max_6": float(r.rho_max[6]),
                              "rho_max_last": float(r.rho_max[-1])}), flush=True)


if __name__ == "__main__":
    main()
