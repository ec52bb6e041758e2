"""Per-cycle records and the summary: period jitter, overruns, latency, solver failures."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass
class CycleRecord:
    """One control cycle. Times are CLOCK_MONOTONIC seconds (comparable across processes
    on one machine); durations are ms."""

    k: int
    tick_s: float            # when the cycle started
    deadline_s: float        # when it should have started
    flight_t_s: float | None  # flight time given to the controller (None if not run)
    mode: str                # failsafe mode after this cycle
    estimate: str            # "valid", "stale", "invalid", "none"
    estimate_age_ms: float | None
    latency_ms: float | None  # estimate read -> command sent
    work_ms: float           # cycle start -> end of preparation
    feedback_ms: float = 0.0
    preparation_ms: float = 0.0
    gains_ms: float = 0.0
    tubes_ms: float = 0.0
    qp_status: str | None = None
    qp_relaxed: bool = False  # solved only with the nominal bounds (RTI._solve_untightened)
    qp_iterations: int | None = None
    rho_u_max: float | None = None
    command_rad_s: list = field(default_factory=list)
    armed: bool = False
    overrun: bool = False
    reinitialised: bool = False
    position: list | None = None
    prediction: dict | None = None   # with log_prediction: x, u, x_pred, u_pred, rho_u, tube

    def to_json(self) -> str:
        return json.dumps(asdict(self), allow_nan=False, default=_default)


def _default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(type(obj).__name__)


def _pct(values, q) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


class LoopStats:
    """Accumulates cycles; `summary()` is printed on exit and on SIGUSR1."""

    def __init__(self, period_s: float, overrun_fraction: float):
        self.period_s = period_s
        self.overrun_fraction = overrun_fraction
        self.cycles = 0
        self.overruns = 0
        self.reinit_overruns = 0
        self.solver_failures = 0
        self.modes: dict[str, int] = {}
        self._intervals_ms: list[float] = []
        self._lateness_ms: list[float] = []
        self._latency_ms: list[float] = []
        self._work_ms: list[float] = []
        self._last_tick_s: float | None = None

    def is_overrun(self, tick_s: float, deadline_s: float, work_ms: float) -> bool:
        """A cycle over `overrun_fraction` x its period: its work took that long, or it
        started so late that its period did."""
        limit_ms = self.overrun_fraction * self.period_s * 1e3
        late_ms = (tick_s - deadline_s) * 1e3
        return work_ms > limit_ms or late_ms + self.period_s * 1e3 > limit_ms

    def add(self, rec: CycleRecord) -> None:
        self.cycles += 1
        if rec.overrun:
            self.overruns += 1
            self.reinit_overruns += int(rec.reinitialised)
        if rec.qp_status is not None and rec.qp_status != "solved":
            self.solver_failures += 1
        self.modes[rec.mode] = self.modes.get(rec.mode, 0) + 1
        if self._last_tick_s is not None:
            self._intervals_ms.append((rec.tick_s - self._last_tick_s) * 1e3)
        self._last_tick_s = rec.tick_s
        self._lateness_ms.append((rec.tick_s - rec.deadline_s) * 1e3)
        self._work_ms.append(rec.work_ms)
        if rec.latency_ms is not None and rec.flight_t_s is not None:
            self._latency_ms.append(rec.latency_ms)

    def summary(self) -> dict:
        p_ms = self.period_s * 1e3
        dev = np.abs(np.asarray(self._intervals_ms) - p_ms)
        return {
            "cycles": self.cycles, "period_ms": p_ms,
            "overruns": self.overruns, "overruns_at_reinitialisation": self.reinit_overruns,
            "solver_failures": self.solver_failures, "modes": dict(self.modes),
            "period_jitter_ms": {"median": _pct(dev, 50), "p99": _pct(dev, 99),
                                 "max": float(dev.max()) if len(dev) else None},
            "start_lateness_ms": {"median": _pct(self._lateness_ms, 50),
                                  "p99": _pct(self._lateness_ms, 99)},
            "latency_ms": {"median": _pct(self._latency_ms, 50),
                           "p99": _pct(self._latency_ms, 99), "count": len(self._latency_ms)},
            "work_ms": {"median": _pct(self._work_ms, 50), "p99": _pct(self._work_ms, 99)},
        }


def format_summary(s: dict, extra: dict | None = None) -> str:
    def f(v):
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3f}"
    lines = [
        f"cycles {s['cycles']} at {s['period_ms']:.1f} ms; overruns {s['overruns']} "
        f"({s['overruns_at_reinitialisation']} at controller re-initialisation); "
        f"solver failures {s['solver_failures']}",
        f"  period jitter ms: median {f(s['period_jitter_ms']['median'])} "
        f"p99 {f(s['period_jitter_ms']['p99'])} max {f(s['period_jitter_ms']['max'])}",
        f"  receive-to-send latency ms: median {f(s['latency_ms']['median'])} "
        f"p99 {f(s['latency_ms']['p99'])} (n={s['latency_ms']['count']})",
        f"  cycle work ms: median {f(s['work_ms']['median'])} p99 {f(s['work_ms']['p99'])}",
        f"  cycles per mode: {s['modes']}",
    ]
    for key, value in (extra or {}).items():
        lines.append(f"  {key}: {value}")
    return "\n".join(lines)
