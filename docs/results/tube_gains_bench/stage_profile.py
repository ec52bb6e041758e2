"""Where the gains + tubes stage goes, in a plain nominal flight (no KKT-LU timed between
cycles, unlike `flightctl bench`): each sub-step timed by wrapping it, median and p99 in us.

    PYTHONPATH=TREE python docs/results/tube_gains_bench/stage_profile.py track-A infinite-tail

TREE is this repository or a copy of main (db00064) for the before figures; extra
arguments KEY=VALUE are controller settings (remark3=own-stage).
"""

import functools
import sys
import time

import numpy as np

import flightctl.controllers as C
import flightctl.gains as G
from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

scenario, tube_gains = sys.argv[1], sys.argv[2]
settings = dict(a.split("=") for a in sys.argv[3:])
times: dict[str, list] = {}


def timed(owner, name):
    f = getattr(owner, name)
    times[name] = []

    @functools.wraps(f)
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        out = f(*args, **kwargs)
        times[name].append((time.perf_counter() - start) * 1e6)
        return out
    setattr(owner, name, wrapper)


for name in ("tube_gain_problem", "stage_gains", "own_stage_gains"):
    timed(C, name)
timed(G, "regularised_stage_hessians")
timed(C.Controller, "active_set")
timed(C.Controller, "_tubes")
sc = load_scenario(scenario)
controller = make_controller("st-mpc", sc, horizon=25, tube_gains=tube_gains, **settings)
total = []
fly(sc, controller, on_cycle=lambda t, x, u, c: total.append(
    (c.times.gains + c.times.tubes) * 1e3))
print(f"{scenario} tube_gains={tube_gains} {settings}: gains + tubes median "
      f"{np.median(total):.0f} us, p99 {np.percentile(total, 99):.0f} us")
for name, v in times.items():
    if v:
        print(f"  {name:28s} median {np.median(v):6.0f} us  p99 {np.percentile(v, 99):6.0f} us"
              f"  ({len(v)} calls)")
