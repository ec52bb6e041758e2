"""The cycle budget: a point in time by which a cycle's work must be done, and the measured
cost of the steps that must fit before it.

ProxQP has no time limit, and it cannot be resumed where it stopped: a solve continued
from its previous result (WARM_START_WITH_PREVIOUS_RESULT, chunks of 5 outer iterations)
ran to 50 outer iterations where the uninterrupted solve took 12 (the aperture's and
track-A's soft QPs, ProxQP 0.8), and a warm start from (x, y, z) takes no box duals, so a
solve cannot be cut into chunks with a clock check between them. What ProxQP
does offer: with `max_iter = c` its first c outer iterations are those of the
uninterrupted solve, so a solve that converges within c ends bit-identical. Hence the
budget is kept by (a) a clock check before each stage (hard QP, soft QP, the untightened
re-solve, each Gauss-Newton iteration of an in-flight initialisation) and (b) each solve's
outer-iteration cap set from the time left and the cost per outer iteration measured over
the recent solves of that QP, in thread CPU time (`WorkCost.predicted_s`). A stage that
cannot fit ends the feedback as SolveStatus.DEADLINE: a failed solve (FALLBACK in the
service), never a late cycle.

The rule, in numbers (the service, `flightctl.service.loop`): a cycle's work must end by
its start + the budget (the period less a margin for the scheduler's lateness,
`ServiceConfig.cycle_budget_s`). The feedback may use that budget less the reserve for what
follows it (the preparation and the records: RESERVE_QUANTILE of their recent thread CPU
times), and a QP's outer iterations are capped at the time left / its cost per outer
iteration (ITERATION_QUANTILE of the recent measured CPU costs, `WorkCost.predicted_s`; a
quantile of measured costs, no factor on top: a normal solve is never cut on a quiet
machine, where the time left is ~3x what it needs).

Limit: (b) predicts from measured costs. The outer iterations of a QP that does not
converge cost 7-11x a normal one's (ProxQP refactorises each): the first such solve can
overrun the time left by up to that ratio; after it, the cap counts with its cost
(`WorkCost.add_cut`) until a solve's iterations cost their usual again. The plausibility
gate keeps the estimates that led there (|r| = 1e30, f32 max) from the controller. A
preempted process is late whatever it does (`flightctl bench --timer-probe` shows how
often).
"""

from __future__ import annotations

import time
from collections.abc import Callable

COST_WINDOW = 64
"""Recent measurements a cost estimate keeps."""

ITERATION_QUANTILE = 0.9
"""A QP's predicted cost per outer iteration: this quantile of its recent measured ones
(thread CPU time; the slower tenth is the margin, no factor on top)."""

EXPENSIVE_FACTOR = 3.0
"""A cut solve whose outer iterations cost more than this x the median is a QP that does
not converge (ProxQP refactorises each iteration): remembered, see `WorkCost.add_cut`."""


class Deadline:
    """The end of the time a cycle's feedback may take, on a perf clock [s]."""

    def __init__(self, at_s: float, clock: Callable[[], float] = time.perf_counter):
        self.at_s = at_s
        self.clock = clock

    @classmethod
    def after(cls, budget_s: float, clock: Callable[[], float] = time.perf_counter
              ) -> Deadline:
        return cls(clock() + budget_s, clock)

    def remaining_s(self) -> float:
        return self.at_s - self.clock()

    def allows(self, cost_s: float) -> bool:
        """Whether work predicted to take `cost_s` ends before the deadline."""
        return self.remaining_s() >= cost_s


class ShareDeadline(Deadline):
    """A deadline at `at_s` on `clock`, but never sooner than `share_s` of this thread's
    CPU time (`cpu_clock`) from when it is made: the time a preempted process did not run
    does not use up the share (measured: a feedback preempted for 22 ms after its share,
    2x its ~0.5 ms median, was set on the wall clock found it spent and started no QP
    iteration: the one FALLBACK of a 30 s bench, `qp over budget` 1)."""

    def __init__(self, at_s: float, clock: Callable[[], float], share_s: float,
                 cpu_clock: Callable[[], float] = time.thread_time):
        self.at_s = at_s               # `Deadline.__init__`'s, without its call (per cycle)
        self.clock = clock
        self._cpu_clock = cpu_clock
        self._share_s = share_s
        self._cpu_end_s = cpu_clock() + share_s

    def remaining_s(self) -> float:
        wall_s = self.at_s - self.clock()
        if wall_s >= self._share_s:     # the share's part is at most share_s: no CPU clock
            return wall_s               # read (a system call) in a cycle on time
        return max(wall_s, self._cpu_end_s - self._cpu_clock())


class WorkCost:
    """Cost of one step (an outer QP iteration, a preparation) over the last
    `COST_WINDOW` measurements, in a preallocated ring (a list: its median is a sort of 64
    floats, ~3 us, where numpy's median of a masked array took ~30 us, three times a cycle).

    QP iterations are measured in thread CPU time (`time.thread_time`), not wall time: a
    preempted solve says nothing about what the next solve will cost, and measured in wall
    time one preemption used to cap every following solve below what it needs (measured at
    start-up on a loaded machine: 16 ms for 3 outer iterations, then no solve could start,
    so none was measured and the cap never relaxed; the vehicle flew its fallback to the
    ground).
    """

    def __init__(self, window: int = COST_WINDOW):
        self._ring: list[float] = []
        self._sorted: list[float] | None = []   # the ring sorted, None until asked again
        self._window = window
        self._i = 0
        self._expensive_s = 0.0   # a recent step far above the median's multiple ...
        self._attempts_left = 0   # ... remembered for at most this many more attempts

    def add(self, cost_s: float) -> None:
        """A measured step. One within EXPENSIVE_FACTOR x the median ends the memory of
        an expensive one (`add_cut`): this QP's iterations are back to their usual cost."""
        if self._expensive_s and cost_s <= EXPENSIVE_FACTOR * self.median_s(cost_s):
            self._expensive_s, self._attempts_left = 0.0, 0
        if len(self._ring) < self._window:
            self._ring.append(cost_s)
        else:
            self._ring[self._i] = cost_s
            self._i = (self._i + 1) % self._window
        self._sorted = None

    def add_cut(self, cost_s: float) -> None:
        """A solve ended at its cap: its steps cost `cost_s` each. A QP that does not
        converge refactorises every outer iteration (measured 7-11x the median cost of a
        normal one on track-A and the aperture), far above the quantile the cap counts
        with; so while such QPs go on (until a solve's steps cost their usual again, at
        most a window of attempts) the cap counts with this cost, and such a QP overruns
        its share once, not every cycle."""
        expensive = cost_s > EXPENSIVE_FACTOR * self.median_s(cost_s)
        self.add(cost_s)
        if expensive:
            self._expensive_s = max(self._expensive_s, cost_s)
            self._attempts_left = self._window

    @property
    def known(self) -> bool:
        return bool(self._ring)

    def _ordered(self) -> list[float]:
        if self._sorted is None:
            self._sorted = sorted(self._ring)   # once per measurement, however often asked
        return self._sorted

    def worst_s(self, default_s: float = 0.0) -> float:
        return self._ordered()[-1] if self._ring else default_s

    def median_s(self, default_s: float = 0.0) -> float:
        if not self._ring:
            return default_s
        s = self._ordered()
        n = len(s)
        return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])

    def quantile_s(self, q: float, default_s: float = 0.0) -> float:
        """The q-quantile (0..1) of the window: the measurement of that rank, rounded up
        (no interpolation: a cost that was measured)."""
        if not self._ring:
            return default_s
        s = self._ordered()
        return s[min(len(s) - 1, int(-(-q * (len(s) - 1) // 1)))]

    def predicted_s(self) -> float:
        """ITERATION_QUANTILE of the recent costs, or a remembered expensive step's cost
        (`add_cut`): a quantile, so that one slow solve does not cap the next 64."""
        return max(self.quantile_s(ITERATION_QUANTILE), self._expensive_s)

    def steps_within(self, deadline: Deadline, limit: int) -> int:
        """How many steps of this cost fit before `deadline`, at most `limit` (all of
        them while nothing is measured yet). Each call is an attempt: the memory of an
        expensive step lasts a window of attempts, whether or not a solve could start, so
        no state can hold every later solve off."""
        if not self.known:
            return limit
        per_step = self.predicted_s()
        if self._attempts_left:
            self._attempts_left -= 1
            if not self._attempts_left:
                self._expensive_s = 0.0
        if per_step <= 0.0:
            return limit
        return max(0, min(limit, int(deadline.remaining_s() // per_step)))


__all__ = ["EXPENSIVE_FACTOR", "ITERATION_QUANTILE", "Deadline", "ShareDeadline",
           "WorkCost"]
