"""Five recorded QPs for callgrind (callgrind_one.py): the median-iteration QP of the product
per setting among the slack ones whose closest_rows solve ended (dive, track-keep-out,
aperture-low-N25-Qv0.05), one soft and one hard QP of track-keep-out; into data/callgrind_qps.npz.
Usage: python pick_callgrind.py QPS_DIR"""
import sys

import numpy as np

PICK = [("dive-st-mpc-lqr.npz", 8, 28), ("track-keep-out-zoro.npz", 8, 78),
        ("aperture-low-N25-Qv0.05-st-mpc-lqr.npz", 3, 65),
        ("track-keep-out-st-mpc-lqr.npz", 6, 29), ("track-keep-out-st-mpc-lqr.npz", 3, 3)]
out = {}
for n, (f, j, i) in enumerate(PICK):
    d = np.load(f"{sys.argv[1]}/{f}")
    for k in ("H", "g", "C", "lo", "hi", "bl", "bu", "hard_first", "slack"):
        out[f"q{n}_{k}"] = d[f"f{j}_q{i}_{k}"]
    for k in ("group", "has_lower", "has_upper", "slack_penalty", "eps_abs", "max_iter",
              "max_iter_in"):
        out[f"q{n}_{k}"] = d[k]
    out[f"q{n}_source"] = np.asarray(f"{f} f{j} q{i}")
np.savez_compressed(__file__.rsplit("/", 1)[0] + "/data/callgrind_qps.npz", **out)
