"""Per-cycle work of the feedback phase: ProxQP iterations, solves, CPU, for any version.

Runs with whatever `flightctl` is on PYTHONPATH (base or branch: it wraps only
`ProxQPSolver.solve`, which both have). Per cycle: thread CPU of feedback + preparation,
ProxQP iterations of every solve (hard attempts, soft QPs, untightened re-solves), the
number of solves, whether a soft QP was solved and whether the cycle was re-solved
untightened. Prints one JSON line per flight (per-cycle arrays included) so that two
versions can be compared cycle by cycle (`compare.py`).

Usage: python cycle_work.py SCENARIO KINDS DPS [KEY=VALUE ...]   (DPS as worst_cycle.py)
"""

import json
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

COUNT = {"iterations": 0, "solves": 0}
_solve = qpm.ProxQPSolver.solve


def _counted(self, dx0, deadline=None, hard_first=True, certify_slack=None):
    inner = COUNT["iterations"]
    soft_before = self.soft_solves
    sol = _solve(self, dx0, deadline, hard_first=hard_first, certify_slack=certify_slack)
    if self.hard is None:            # a leaf ProxQP solve (hard rows)
        COUNT["iterations"] += sol.iterations
        COUNT["solves"] += 1
    elif self.soft_solves > soft_before:  # the soft QP itself was solved
        COUNT["iterations"] += sol.iterations - (COUNT["iterations"] - inner)
        COUNT["solves"] += 1
    return sol


qpm.ProxQPSolver.solve = _counted


def measure(sc, kind, dp, overrides):
    c = flightctl.make_controller(kind, sc, **overrides)
    solver = c.rti.solver
    cur = {"t": 0.0}
    feedback, prepare = c.feedback, c.prepare

    def timed_feedback(x, t):
        cur["soft"], cur["it"], cur["n"] = solver.soft_solves, COUNT["iterations"], COUNT["solves"]
        start = time.process_time()
        u = feedback(x, t)
        cur["t"] = time.process_time() - start
        return u

    def timed_prepare():
        start = time.process_time()
        prepare()
        cur["t"] += time.process_time() - start

    c.feedback, c.prepare = timed_feedback, timed_prepare
    rec = []

    def record(t, x, u, ctl):
        rec.append((cur["t"] * 1e3, COUNT["iterations"] - cur["it"], COUNT["solves"] - cur["n"],
                    int(solver.soft_solves > cur["soft"]), int(ctl.rti.last_solve_relaxed)))

    res = fly(sc, c, dp=dp, on_cycle=record)
    a = np.array(rec, dtype=float)
    return dict(kind=kind, dp=dp, success=bool(res.success), reason=res.failure_reason,
                cpu_ms=a[:, 0].round(4).tolist(), iterations=a[:, 1].astype(int).tolist(),
                solves=a[:, 2].astype(int).tolist(), soft=a[:, 3].astype(int).tolist(),
                relaxed=a[:, 4].astype(int).tolist(),
                r=np.asarray(res.x)[:, :3].round(12).tolist(),
                reused=int(getattr(solver, "reused_certificates", 0)))


def main():
    name, kinds = sys.argv[1], sys.argv[2].split(",")
    dps = parse_dps(sys.argv[3])
    overrides = parse_sets(sys.argv[4:])
    sc = flightctl.load_scenario(name)
    for kind in kinds:
        for dp in dps:
            out = measure(sc, kind, dp, overrides)
            out["scenario"] = name
            print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
