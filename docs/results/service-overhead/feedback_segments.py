"""Per-segment wall time of the feedback phase (RTI.solve), in-process sim (not part of the
test suite; issue 10, section 6, eleventh session).

    python docs/results/service-overhead/feedback_segments.py [SCENARIO] [N] [KEY=VALUE ...]

Flies SCENARIO (default track-A) with ST-MPC at horizon N (default 25) in-process and wraps
the calls the feedback phase makes (ProxQP update/solve, the certificates, the affine
feedback where present) in perf_counter timers, and `Controller.feedback` in thread CPU
time as well (what preemption by other processes does not inflate). Per cycle after 20
of warm-up: median and
p99 of each segment and of the whole `Controller.feedback`, in us. Runs against any
checkout through PYTHONPATH (a part a checkout lacks is skipped).
"""

import sys
import time

import numpy as np
import yaml

from flightctl import load_scenario, make_controller
from flightctl.config import replace_path
from sitl.closed_loop import fly

scenario = load_scenario(sys.argv[1] if len(sys.argv) > 1 else "track-A")
N = int(sys.argv[2]) if len(sys.argv) > 2 else 25
for item in sys.argv[3:]:   # controller overrides, e.g. qp.affine_feedback=true
    key, _, value = item.partition("=")
    scenario = scenario.with_controller(replace_path(
        scenario.controller, key, yaml.safe_load(value)))
ctrl = make_controller("st-mpc", scenario, horizon=N)
spent: dict[str, float] = {}
cycle: list[dict] = []


def timed(obj, name, label):
    f = getattr(obj, name, None)
    if f is None:
        return

    def call(*a, **k):
        t0 = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            spent[label] = spent.get(label, 0.0) + time.perf_counter() - t0
    setattr(obj, name, call)


class Wrapped:
    """proxsuite's QP object: its update/solve timed."""

    def __init__(self, qp, tag):
        object.__setattr__(self, "_qp", qp)
        object.__setattr__(self, "_tag", tag)

    def __getattr__(self, name):
        v = getattr(self._qp, name)
        if name in ("update", "solve"):
            def call(*a, **k):
                t0 = time.perf_counter()
                try:
                    return v(*a, **k)
                finally:
                    key = f"{self._tag}.qp.{name}"
                    spent[key] = spent.get(key, 0.0) + time.perf_counter() - t0
            return call
        return v

    def __setattr__(self, name, value):
        setattr(self._qp, name, value)


rti = ctrl.rti
s = rti.solver
in_feedback = [False]
for obj, tag in ((s, "soft"), (s.hard, "hard")):
    if obj is not None:
        obj.qp = Wrapped(obj.qp, tag)
timed(s, "proves_infeasible", "proves_infeasible")
timed(s, "a_priori_certificate", "a_priori_certificate")
if s.hard is not None:
    timed(s.hard, "solve", "hard.solve (all)")
timed(s, "solve", "solver.solve (all)")
timed(rti, "_affine_solve", "rti._affine_solve")
timed(rti, "solve", "rti.solve (all)")
fb = ctrl.feedback


def feedback(*a, **k):
    spent.clear()
    c0 = time.thread_time()
    t0 = time.perf_counter()
    u = fb(*a, **k)
    spent["controller.feedback"] = time.perf_counter() - t0
    spent["controller.feedback (thread CPU)"] = time.thread_time() - c0
    cycle.append(dict(spent))
    return u


ctrl.feedback = feedback
prep = ctrl.prepare


def prepare(*a, **k):
    c0 = time.thread_time()
    t0 = time.perf_counter()
    prep(*a, **k)
    cycle[-1]["prepare"] = time.perf_counter() - t0
    cycle[-1]["prepare (thread CPU)"] = time.thread_time() - c0


ctrl.prepare = prepare
fly(scenario, ctrl)
rows = cycle[20:]
keys = sorted({k for r in rows for k in r}, key=lambda k: -np.median([r.get(k, 0) for r in rows]))
print(f"{scenario.name} st-mpc N={N}: {len(rows)} cycles")
for k in keys:
    v = np.array([r.get(k, 0.0) for r in rows]) * 1e6
    print(f"  {k:28s} median {np.median(v):8.1f} p99 {np.percentile(v, 99):8.1f} "
          f"mean {v.mean():8.1f} us  (in {np.mean([k in r for r in rows]) * 100:.0f} % of cycles)")
a = getattr(rti, "affine", None)
if a is not None:
    print(f"  affine: prepared {a.prepared} guessed {a.guessed} stepped {a.stepped} "
          f"unprepared {a.unprepared} accepted {a.accepted} rejected primal "
          f"{a.rejected_primal} dual {a.rejected_dual} corrected {a.corrected}")
