"""Replay recorded estimator samples (profile_flight.py's npz) through a fresh estimator of
this tree, timing each update + tube factor (what `Controller._estimate` times of it).

    python replay.py SAMPLES.npz KEY OUT.jsonl LABEL [SETTINGS_JSON]

KEY: e.g. track-B_0. REPEAT (default 5) replays; EVICT=MB (default 0): between two
updates write that many MB (the QPs of a flight evict the estimator's code and data: 0 is a
warm tight loop). CALLGRIND=1: no timing, one replay, instrumentation on only inside the
updates (run under valgrind --tool=callgrind --collect-atstart=no). Prints / appends the
per-update times and the final estimates (for the equality check between trees).
"""
import json  # noqa: I001  (flightctl before numpy, on purpose)
import os
import sys
import time

import flightctl  # noqa: F401  first: its OPENBLAS_NUM_THREADS=1 (as the CLI) precedes numpy
import numpy as np

from flightctl.config import EstimationConfig
from flightctl.estimation import make_estimator
from flightctl.scenario import load_scenario

NOISE = (0.002, 0.01, 0.001, 0.01)
npz, key, out, label = sys.argv[1:5]
settings = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
REPEAT = int(os.environ.get("REPEAT", 5))
EVICT = float(os.environ.get("EVICT", 0))
CALLGRIND = os.environ.get("CALLGRIND") == "1"
d = np.load(npz)
X, U, XN, IV = (d[f"{key}_{s}"] for s in ("x", "u", "xn", "iv"))
sc = load_scenario(key.rsplit("_", 1)[0])
cc = sc.controller
cfg = EstimationConfig(**{**{f.name: getattr(cc.estimation, f.name)
                             for f in cc.estimation.__dataclass_fields__.values()},
                          "enabled": True, **settings})
period = cc.dt_s          # Controller.period_s without a period override
est = make_estimator(sc.vehicle, period, cc.param_deviation_max, cfg, odometry_noise_std=NOISE)
junk = np.zeros(int(EVICT * 131072)) if EVICT else None
KIND = os.environ.get("EVICT_KIND", "write")   # write | matmul | flight: what runs between updates
if KIND == "matmul":
    mA = np.random.default_rng(0).normal(size=(300, 300))
if KIND == "flight":     # a controller's preparation + feedback between two updates
    from flightctl import make_controller as _mc  # noqa: E402
    _ctrl = _mc("st-mpc", sc)
    _x0 = np.zeros(13)
    _x0[6] = 1.0
if CALLGRIND:
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from valgrind_toggle import toggle  # noqa: E402
clock = time.perf_counter
times, states = [], []
for rep in range(1 if CALLGRIND else REPEAT):
    est.reset()
    t_rep = []
    for k in range(len(X)):
        x = X[k]
        iv = None if np.isnan(IV[k]) else float(IV[k])
        if junk is not None:
            if KIND == "write":
                junk += 1.0
            elif KIND == "matmul":
                for _ in range(int(EVICT)):
                    mA @ mA
            elif KIND == "flight":
                for _ in range(int(EVICT)):
                    _ctrl.rti.prepare(0.0)
        if CALLGRIND:
            toggle()
        t0 = clock()
        est.update(x, U[k], XN[k], iv)
        est.param_factor()
        t1 = clock()
        if CALLGRIND:
            toggle()
        t_rep.append((t1 - t0) * 1e3)
        if rep == 0:
            states.append(np.concatenate([est.p_hat, est.covariance.ravel(),
                                          est.param_factor().ravel()]))
    times.append(t_rep)
states = np.array(states)
np.save(out + f".{label}.states.npy", states)
T = np.array(times)
line = {"label": label, "key": key, "settings": settings, "evict_mb": EVICT,
        "load": os.getloadavg()[0], "times": T.tolist(), "jumps": est.jumps}
if not CALLGRIND:
    with open(out, "a") as f:
        f.write(json.dumps(line) + "\n")
    flat = T[:, 1:].ravel()
    print(f"{label} {key} evict {EVICT} median {np.median(flat):.4f} p99 "
          f"{np.percentile(flat, 99):.4f} load {line['load']:.1f}")
