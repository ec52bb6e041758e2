"""The loop's clock: the wall's monotonic clock, or virtual time (lockstep, tests).

`now_s()` is what deadlines, estimate ages, heartbeats and the failsafe's timers use;
`perf_s()` only measures durations (cycle work, receive-to-send latency); `cpu_s()` is this
thread's CPU time (a feedback's share of the cycle budget, `flightctl.deadline`).
"""

from __future__ import annotations

import time


class _Durations:
    """Durations are measured on the real clocks whatever `now_s` is (the clocks
    themselves, not Python functions around them: the loop reads them several times
    between the estimate and the command)."""

    perf_s = staticmethod(time.perf_counter)
    cpu_s = staticmethod(time.thread_time)


class MonotonicClock(_Durations):
    virtual = False

    now_s = staticmethod(time.monotonic)


class VirtualClock(_Durations):
    """Time that moves only when told (`set`): the lockstep loop and unit tests."""

    virtual = True

    def __init__(self, start_s: float = 0.0):
        self._now_s = start_s

    def now_s(self) -> float:
        return self._now_s

    def set(self, now_s: float) -> None:
        self._now_s = now_s
