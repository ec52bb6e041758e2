"""Per-cycle records and the summary: period jitter, overruns, latency, solver failures.

The summary's medians and p99s come from fixed logarithmic histograms (`LogHistogram`),
not from a list of every cycle: memory stays the same however long the service runs, and a
quantile is within one bin (1.2 %) of the exact one.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields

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
    receive_ms: float = 0.0  # of it: polling the link(s), decoding, gating, handling
    feedback_ms: float = 0.0
    preparation_ms: float = 0.0
    gains_ms: float = 0.0
    tubes_ms: float = 0.0
    qp_status: str | None = None
    qp_relaxed: bool = False  # solved only with the nominal bounds (RTI._solve_untightened)
    qp_iterations: int | None = None
    rho_u_max: float | None = None
    # per limit (flightctl.envelope row label), the slack of the soft rows of the QP that
    # was solved: > 0 where the plan had to break that limit; None with hard rows (strict)
    slack: dict | None = None
    command_rad_s: list = field(default_factory=list)
    armed: bool = False
    overrun: bool = False
    reinitialised: bool = False
    position: list | None = None
    prediction: dict | None = None   # with log_prediction: x, u, x_pred, u_pred, rho_u, tube
    phase: str | None = None         # flight phase after this cycle (service.phases)
    p_hat: list | None = None        # with estimation: (gx, gy, gz m, m_p kg) after this
    p_std: list | None = None        # cycle's update, and its std
    estimation_ms: float | None = None

    def to_json(self) -> str:
        # a shallow dict: dataclasses.asdict deep-copies every list and dict first (~80 us
        # of the ~120 us a record took; the values are only read here)
        return json.dumps({name: getattr(self, name) for name in _RECORD_FIELDS},
                          allow_nan=False, default=_default)


_RECORD_FIELDS = tuple(f.name for f in fields(CycleRecord))


def _default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(type(obj).__name__)


class LogHistogram:
    """Counts of non-negative values in logarithmic bins; quantiles within one bin width.

    Bins are `BINS_PER_DECADE` per factor of ten between `LO` and `HI` (ms); values at or
    below `LO` share the first bin, values above `HI` the last. The maximum is exact.
    """

    LO, HI = 1e-4, 1e6
    BINS_PER_DECADE = 200

    def __init__(self):
        self._log_lo = math.log10(self.LO)
        self.n_bins = int(round((math.log10(self.HI) - self._log_lo) * self.BINS_PER_DECADE))
        self.counts = np.zeros(self.n_bins + 1, dtype=np.int64)
        self.count = 0
        self.max = -math.inf

    def add(self, value: float) -> None:
        self.count += 1
        if value > self.max:
            self.max = value
        if value <= self.LO:
            i = 0
        else:
            i = min(self.n_bins, int((math.log10(value) - self._log_lo)
                                     * self.BINS_PER_DECADE) + 1)
        self.counts[i] += 1

    def quantile(self, q: float) -> float | None:
        """The q-quantile (0..1): the geometric centre of the bin it falls in."""
        if self.count == 0:
            return None
        rank = q * (self.count - 1)
        i = int(np.searchsorted(np.cumsum(self.counts), rank, side="right"))
        if i == 0:
            return 0.0
        lo = self._log_lo + (i - 1) / self.BINS_PER_DECADE
        return min(10 ** (lo + 0.5 / self.BINS_PER_DECADE), self.max)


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
        self._jitter_ms = LogHistogram()        # |interval - period|
        self._lateness_ms = LogHistogram()
        self._latency_ms = LogHistogram()
        self._work_ms = LogHistogram()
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
            interval_ms = (rec.tick_s - self._last_tick_s) * 1e3
            self._jitter_ms.add(abs(interval_ms - self.period_s * 1e3))
        self._last_tick_s = rec.tick_s
        self._lateness_ms.add(max(0.0, (rec.tick_s - rec.deadline_s) * 1e3))
        self._work_ms.add(rec.work_ms)
        if rec.latency_ms is not None and rec.flight_t_s is not None:
            self._latency_ms.add(rec.latency_ms)

    def summary(self) -> dict:
        p_ms = self.period_s * 1e3
        j, late, lat, work = self._jitter_ms, self._lateness_ms, self._latency_ms, self._work_ms
        return {
            "cycles": self.cycles, "period_ms": p_ms,
            "overruns": self.overruns, "overruns_at_reinitialisation": self.reinit_overruns,
            "solver_failures": self.solver_failures, "modes": dict(self.modes),
            "period_jitter_ms": {"median": j.quantile(0.5), "p99": j.quantile(0.99),
                                 "max": j.max if j.count else None},
            "start_lateness_ms": {"median": late.quantile(0.5), "p99": late.quantile(0.99)},
            "latency_ms": {"median": lat.quantile(0.5), "p99": lat.quantile(0.99),
                           "count": lat.count},
            "work_ms": {"median": work.quantile(0.5), "p99": work.quantile(0.99),
                        "max": work.max if work.count else None},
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
