"""Preparation time with and without estimation.tube_learning (track-A, 4 s, the pair),
interleaved: python timing_learning.py [rounds]"""
import dataclasses
import os
import sys

import numpy as np

import flightctl
from flightctl import make_controller
from sitl.closed_loop import fly

PAIR = {"estimation.enabled": True, "estimation.first_sample_feedback": "model",
        "estimation.exact_sample_noise": "model_error_std"}
rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
sc = dataclasses.replace(flightctl.load_scenario("track-A"), duration_s=4.0)
times = {"off": [], "estimator-gain": []}
for _round in range(rounds):
    for mode in times:
        c = make_controller("st-mpc", sc, **PAIR, **{"estimation.tube_learning": mode})
        prep = []

        def on_cycle(t, x, u, c, prep=prep):
            prep.append(c.times.preparation)

        fly(sc, c, on_cycle=on_cycle)
        times[mode].append(prep[5:])
print(f"load {os.getloadavg()[0]:.1f}; preparation [ms] over {rounds} interleaved flights")
for mode, ts in times.items():
    t = np.concatenate(ts)
    print(f"{mode:15s} median {np.median(t):.3f}  p99 {np.percentile(t, 99):.3f}")
