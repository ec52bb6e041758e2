"""(Copy of ../parts_wrap.py with `sendto.preempted`: whether the thread was preempted
inside the command's sendto, as a count.)

`flightctl serve` with every part of `Service.cycle` timed in wall time (perf_counter),
per cycle, so that the bench's "service overhead" (cycle work less feedback + preparation)
can be split into its parts. Run by `bench_parts.py`; not part of the test suite.

Each wrapped call costs ~0.3 us of its own (counted in its part); what no wrapped part
covers is reported as `rest of cycle` (the cycle's own lines: deadlines, records up to
the end of the preparation). Parts that run after the work's end (the records, the budget
planning) are reported but are not in the overhead.
"""

import atexit
import json
import os
import resource
import sys
import time

from flightctl.cli import main
from flightctl.service import loop

rows: list = []
spent: dict[str, float] = {}
perf = time.perf_counter


def timed(obj, name: str, label: str) -> None:
    f = getattr(obj, name, None)
    if f is None:
        return

    def call(*a, **k):
        t0 = perf()
        try:
            return f(*a, **k)
        finally:
            spent[label] = spent.get(label, 0.0) + perf() - t0
    setattr(obj, name, call)


SERVICE = ("_handle", "_attitude_ok", "_phase_cycle", "_entered_regulation", "_regulate",
           "_announce_transitions", "_announce_phases", "_degraded_mode",
           "_with_a_solve_s_share", "_plan_budget", "_watchdog", "_prewarm_in_slack")


def instrumented(build):
    def make(*a, **k):
        svc = build(*a, **k)
        for name in ("poll", "send", "send_heartbeat_if_due"):
            timed(svc.link, name, "link." + name)
        for name in SERVICE:
            timed(svc, name, name)
        for name in ("state", "consumed", "on_odometry"):
            timed(svc.tracker, name, "tracker." + name)
        timed(svc.tracker.gate, "process", "gate.process")
        for name in ("begin_cycle", "command", "after_feedback", "sent"):
            timed(svc.failsafe, name, "fs." + name)
        timed(svc.output, "encode", "output.encode")
        if svc.degraded is not None:
            for name in ("sent", "on_message", "odometry_valid"):
                timed(svc.degraded, name, "deg." + name)
        for name in ("feedback", "prepare", "initialize"):
            timed(svc.controller, name, "ctrl." + name)
        timed(svc.stats, "add", "stats.add")
        if getattr(svc, "_for_degraded", None).__class__.__name__ == "PendingInputs":
            timed(svc._for_degraded, "sent", "pending.sent")
        timed(svc._feedback, "add", "feedback_cost.add")
        svc.link._conn.port = _TimedSocket(svc.link._conn.port)
        for i, sink in enumerate(svc.sinks):
            timed(sink, "cycle", f"sink{i}.cycle")
        return svc
    return make


class _TimedSocket:
    """The link's socket with its system calls timed (`sendto`, `recvfrom_into`)."""

    def __init__(self, sock):
        self._sock = sock

    def __getattr__(self, name):
        return getattr(self._sock, name)

    def sendto(self, *a):
        r0 = resource.getrusage(resource.RUSAGE_THREAD)
        t0 = perf()
        try:
            return self._sock.sendto(*a)
        finally:
            spent["sys.sendto"] = spent.get("sys.sendto", 0.0) + perf() - t0
            r1 = resource.getrusage(resource.RUSAGE_THREAD)
            # counts, not times (x 1e-3 so that the rows' "ms" are counts): the thread
            # was switched out inside the sendto (involuntarily: preempted)
            spent["sendto.preempted"] = (spent.get("sendto.preempted", 0.0)
                                         + 1e-3 * (r1.ru_nivcsw > r0.ru_nivcsw))

    def recvfrom_into(self, *a):
        t0 = perf()
        try:
            return self._sock.recvfrom_into(*a)
        finally:
            spent["sys.recvfrom_into"] = spent.get("sys.recvfrom_into", 0.0) + perf() - t0


_cycle = loop.Service.cycle


def measured_cycle(self, *a, **k):
    spent.clear()
    t0 = perf()
    rec = _cycle(self, *a, **k)
    spent["TOTAL"] = perf() - t0
    if rec.flight_t_s is not None:
        rows.append({"work_ms": rec.work_ms, "ctrl_ms": rec.feedback_ms + rec.preparation_ms,
                     "latency_ms": rec.latency_ms, "receive_ms": rec.receive_ms,
                     **{k2: v * 1e3 for k2, v in spent.items()}})
    return rec


loop.build_service = instrumented(loop.build_service)
loop.Service.cycle = measured_cycle


@atexit.register
def _dump():
    with open(os.environ["FLIGHTCTL_EXP_OUT"], "w") as fh:
        json.dump(rows, fh)


if __name__ == "__main__":
    sys.argv = ["flightctl"] + sys.argv[1:]
    sys.exit(main())
