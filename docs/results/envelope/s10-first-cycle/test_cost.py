"""What the a-priori test (`ProxQPSolver.a_priori_certificate`: `pair_certificate` and its
verification) costs per cycle, against the cycle itself, in the same flight (a ratio of two
thread-CPU times of one process, so the VM's speed state cancels).

python test_cost.py SCENARIO KINDS DPS [KEY=VALUE ...]   (DPS as worst_cycle.py)
Per controller: cycles, cycles in which the test ran, median and p90 / max of its CPU per
cycle where it ran, and sum(test) / sum(cycle) over the flights.
"""

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from worst_cycle import parse_dps  # noqa: E402

import flightctl  # noqa: E402
from flightctl import qp as qpm  # noqa: E402
from flightctl.campaign.command import parse_sets  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

SPENT = {"test": 0.0}
_test = qpm.ProxQPSolver.a_priori_certificate


def _timed(self, dx0, slack):
    start = time.thread_time()
    y = _test(self, dx0, slack)
    SPENT["test"] += time.thread_time() - start
    return y


qpm.ProxQPSolver.a_priori_certificate = _timed


def main():
    name, kinds, dps = sys.argv[1], sys.argv[2].split(","), parse_dps(sys.argv[3])
    overrides = parse_sets(sys.argv[4:])
    sc = flightctl.load_scenario(name)
    for kind in kinds:
        tests, cycles = [], []
        for dp in dps:
            c = flightctl.make_controller(kind, sc, **overrides)
            feedback, prepare, cur = c.feedback, c.prepare, {}

            def timed_feedback(x, t, feedback=feedback, cur=cur):
                cur["test0"], start = SPENT["test"], time.thread_time()
                u = feedback(x, t)
                cur["t"] = time.thread_time() - start
                return u

            def timed_prepare(prepare=prepare, cur=cur):
                start = time.thread_time()
                prepare()
                cur["t"] += time.thread_time() - start

            def record(t, x, u, ctl, cur=cur, tests=tests, cycles=cycles):
                tests.append(SPENT["test"] - cur["test0"])
                cycles.append(cur["t"])

            c.feedback, c.prepare = timed_feedback, timed_prepare
            fly(sc, c, dp=dp, on_cycle=record)
        t, cyc = np.array(tests) * 1e3, np.array(cycles) * 1e3
        ran = t > 0
        print(f"| {name} | {kind} | {len(t)} | {int(ran.sum())} | "
              f"{np.median(t[ran]) if ran.any() else 0:.3f} | "
              f"{np.percentile(t[ran], 90) if ran.any() else 0:.3f} / "
              f"{t.max():.3f} | {np.median(cyc):.2f} | {t.sum() / cyc.sum():.3f} |", flush=True)


if __name__ == "__main__":
    main()
