"""Real-time hygiene: each measure is attempted where the OS permits and logged once,
saying whether it took effect."""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import time

from flightctl.service.config import RealtimeConfig

log = logging.getLogger(__name__)

MCL_CURRENT, MCL_FUTURE = 1, 2


def set_fifo(priority: int) -> bool:
    if priority <= 0:
        log.info("rt: SCHED_FIFO not requested (priority 0): scheduling policy unchanged")
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        log.warning("rt: SCHED_FIFO priority %d NOT in effect: %s", priority, exc)
        return False
    log.info("rt: SCHED_FIFO priority %d in effect", priority)
    return True


def set_affinity(cpus: tuple[int, ...]) -> bool:
    if not cpus:
        log.info("rt: CPU affinity not requested: %s", sorted(os.sched_getaffinity(0)))
        return False
    try:
        os.sched_setaffinity(0, set(cpus))
    except (OSError, AttributeError) as exc:
        log.warning("rt: CPU affinity %s NOT in effect: %s", list(cpus), exc)
        return False
    log.info("rt: CPU affinity %s in effect", sorted(os.sched_getaffinity(0)))
    return True


def lock_memory(enabled: bool) -> bool:
    if not enabled:
        log.info("rt: mlockall not requested: memory may be paged out")
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            log.warning("rt: mlockall NOT in effect: %s (raise LimitMEMLOCK / "
                        "RLIMIT_MEMLOCK)", os.strerror(err))
            return False
    except (OSError, AttributeError) as exc:
        log.warning("rt: mlockall NOT in effect: %s", exc)
        return False
    log.info("rt: mlockall(MCL_CURRENT | MCL_FUTURE) in effect")
    return True


class GcPolicy:
    """Garbage collector frozen and disabled in flight; young generations collected in slack.

    `settle` (before the loop) collects once and moves everything alive to the permanent
    generation (gc.freeze): the start-up's ~100 000 objects (casadi, scipy, the controller)
    are never walked again. That full collection took 107 ms on a loaded two-core machine,
    and counting the frozen objects for the log (gc.get_freeze_count walks them) another
    ~35 ms; both used to run at arming, inside the first cycle, whose feedback then came
    ~130 ms late and whose solve the cycle budget refused. `enter_flight` (at arming) collects
    only what was made since, freezes it and disables automatic collection, so no
    collection can start inside a cycle; `collect_in_slack` runs a generation-0/1
    collection only when there is time left. `leave_flight` re-enables the collector;
    what was frozen stays frozen (unfreezing it would make the next arming's collection
    the slow one again) until `release` (the end of the process's use of it).
    """

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.in_flight = False
        self.settled = False
        self.collections = 0

    def settle(self) -> None:
        if not self.enabled:
            return
        gc.collect()
        gc.freeze()
        self.settled = True
        # not in flight: counting the frozen objects walks all of them (~40 ms)
        log.info("rt: gc collected and %d objects frozen", gc.get_freeze_count())

    def enter_flight(self) -> None:
        if not self.enabled or self.in_flight:
            return
        if not self.settled:
            self.settle()
        start_s = time.perf_counter()
        gc.collect()          # only what is not frozen: the objects made since `settle`
        gc.freeze()
        gc.disable()
        self.in_flight = True
        log.info("rt: gc disabled in flight (%.2f ms)", (time.perf_counter() - start_s) * 1e3)

    def leave_flight(self) -> None:
        if self.in_flight:
            gc.enable()
            self.in_flight = False

    def release(self) -> None:
        """Out of flight for good: the frozen objects are the collector's again."""
        self.leave_flight()
        if self.settled:
            gc.unfreeze()
            self.settled = False

    def collect_in_slack(self, slack_s: float, period_s: float) -> bool:
        if not self.in_flight or slack_s < 0.5 * period_s:
            return False
        count0 = gc.get_count()[0]
        if count0 < 700:
            return False
        gc.collect(1)
        self.collections += 1
        return True


def apply(cfg: RealtimeConfig) -> dict:
    """Apply the measures of `cfg`; return which took effect (for the stats record)."""
    return {"sched_fifo": set_fifo(cfg.sched_fifo_priority),
            "cpu_affinity": set_affinity(cfg.cpu_affinity),
            "mlockall": lock_memory(cfg.mlockall),
            "gc_freeze": cfg.gc_freeze}

