"""Thread CPU time per part of `Service.cycle` (not part of the test suite; issue 10, §6).

    python docs/results/service-overhead/cycle_phases.py [CYCLES]

The `cycle_cpu.py` harness (one process, a real loopback link, the SITL's traffic), with
each part the cycle calls wrapped in a thread-CPU timer (inclusive: `_handle` contains
`tracker.on_odometry`; `_degraded_mode` contains `deg.on_message` and
`deg.odometry_valid`). Per armed cycle after 50 of warm-up: median, mean and p99 in us,
largest first. Runs against any checkout through PYTHONPATH (a part a checkout lacks is
skipped).
"""

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import cycle_cpu  # noqa: E402

from flightctl.service import loop  # noqa: E402

REPO = os.path.join(os.path.dirname(os.path.abspath(loop.__file__)), "..", "..")
SERVICE_PARTS = ("_handle", "_phase_cycle", "_announce_transitions", "_announce_phases",
                 "_reserve_s", "_with_a_solve_s_share", "_plan_budget", "_degraded_mode",
                 "_regulate", "_entered_regulation", "_watchdog")
spent: dict[str, int] = {}


def timed(obj, name: str, label: str | None = None) -> None:
    f = getattr(obj, name, None)
    if f is None:
        return
    label = label or name

    def call(*a, **k):
        c0 = time.thread_time_ns()
        try:
            return f(*a, **k)
        finally:
            spent[label] = spent.get(label, 0) + time.thread_time_ns() - c0
    setattr(obj, name, call)


def instrumented_build(build):
    def make(*a, **k):
        svc = build(*a, **k)
        for name in ("poll", "send", "send_heartbeat_if_due"):
            timed(svc.link, name, "link." + name)
        for name in SERVICE_PARTS:
            timed(svc, name)
        for name in ("state", "consumed", "on_odometry"):
            timed(svc.tracker, name, "tracker." + name)
        for name in ("begin_cycle", "command", "after_feedback", "sent"):
            timed(svc.failsafe, name, "fs." + name)
        timed(svc.output, "encode", "output.encode")
        if svc.degraded is not None:
            for name in ("attitude_ok", "sent", "on_message", "odometry_valid"):
                timed(svc.degraded, name, "deg." + name)
        if svc.parts.estimator_feed is not None:
            timed(svc.parts.estimator_feed, "after_send", "feed.after_send")
        timed(svc.stats, "add", "stats.add")
        for i, sink in enumerate(svc.sinks):
            timed(sink, "cycle", f"sink{i}.cycle")
        return svc
    return make


def main(cycles: int) -> None:
    rows = []
    cycle = loop.Service.cycle

    def measured_cycle(self, *a, **k):
        spent.clear()
        c0 = time.thread_time_ns()
        rec = cycle(self, *a, **k)
        spent["TOTAL"] = time.thread_time_ns() - c0
        if self.failsafe.armed and rec.flight_t_s is not None:
            rows.append(dict(spent))
        return rec
    loop.build_service = instrumented_build(loop.build_service)
    loop.Service.cycle = measured_cycle
    r = cycle_cpu.main(cycles, os.path.join(REPO, "config", "flightctl.yaml"))
    rows = rows[50:]
    print({k: r[k] for k in ("cycles", "modes", "cycle_cpu_ms", "controller_cpu_ms",
                             "service_cpu_ms", "load_average")})
    names = sorted({k for row in rows for k in row},
                   key=lambda k: -np.median([row.get(k, 0) for row in rows]))
    for name in names:
        v = np.array([row.get(name, 0) for row in rows]) / 1e3
        print(f"{name:28s} median {np.median(v):8.1f} us  mean {v.mean():8.1f}  "
              f"p99 {np.percentile(v, 99):8.1f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
