"""Why the controller costs more in the service than in `flightctl bench`: the same
flight (track-A, st-mpc, the service's 50 Hz), in-process, with what the service does
between two cycles imitated after each one:

- `none`: nothing (as `flightctl bench`: cycles back to back);
- `sleep`: time.sleep for the rest of the 20 ms period (as the service);
- `spin`: busy-wait for the rest of the period (the core stays ours);
- `sleep+spinN`: sleep, then busy-wait the last N ms before the next cycle.

Modes are flown in turns (one flight of each per repeat), so all see the same load.
Per mode: controller wall ms (feedback + preparation) and thread CPU ms, median and p99.

    python docs/results/service-overhead/cold_cycle.py [REPEAT] [MODES] > OUT.json
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

PERIOD_S = 0.02


def _wait(mode: str, until_s: float) -> None:
    if mode == "none":
        return
    if mode == "spin":
        while time.perf_counter() < until_s:
            pass
        return
    spin_s = float(mode.partition("+spin")[2] or 0) * 1e-3
    delay = until_s - spin_s - time.perf_counter()
    if delay > 0:
        time.sleep(delay)
    while time.perf_counter() < until_s:
        pass


def main() -> None:
    repeat = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    modes = (sys.argv[2] if len(sys.argv) > 2 else "none,sleep,spin,sleep+spin1").split(",")
    scenario = load_scenario("track-A")
    wall = {m: [] for m in modes}
    cpu = {m: [] for m in modes}
    for _ in range(repeat):
        for mode in modes:
            controller = make_controller("st-mpc", scenario, period_s=PERIOD_S)
            feedback, prepare = controller.feedback, controller.prepare
            state = {"t0": 0.0, "c0": 0.0, "next": None}

            def timed_feedback(x, t, feedback=feedback, state=state, mode=mode):
                if state["next"] is not None:
                    _wait(mode, state["next"])
                state["t0"], state["c0"] = time.perf_counter(), time.thread_time()
                return feedback(x, t)

            def timed_prepare(prepare=prepare, state=state, mode=mode):
                prepare()
                wall[mode].append((time.perf_counter() - state["t0"]) * 1e3)
                cpu[mode].append((time.thread_time() - state["c0"]) * 1e3)
                state["next"] = state["t0"] + PERIOD_S

            controller.feedback, controller.prepare = timed_feedback, timed_prepare
            fly(scenario, controller)

    def st(v):
        a = np.asarray(v[1:])   # the first cycle after initialisation left out
        return {"median": round(float(np.median(a)), 3),
                "p99": round(float(np.percentile(a, 99)), 3), "n": int(a.size)}

    print(json.dumps({"load_average": os.getloadavg(), "repeat": repeat,
                      "controller_wall_ms": {m: st(wall[m]) for m in modes},
                      "controller_cpu_ms": {m: st(cpu[m]) for m in modes}}, indent=1))


if __name__ == "__main__":
    main()
