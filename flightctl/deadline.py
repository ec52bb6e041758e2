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
the recent solves of that QP (`WorkCost.predicted_s`). A stage that cannot fit ends the feedback
as SolveStatus.DEADLINE: a failed solve (FALLBACK in the service), never a late cycle.

Limit: (b) predicts from measured costs. The outer iterations of a QP that does not
converge cost 7-11x a normal one's (ProxQP refactorises each), more than COST_SAFETY allows:
the first such solve overruns the time left by up to that ratio / 3; after it, the cap
counts with its cost (`WorkCost.add_cut`). A preempted process is late whatever it does
(`flightctl bench --timer-probe` shows how often).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

COST_WINDOW = 64
"""Recent measurements a cost estimate keeps (the worst of them is the estimate)."""

COST_SAFETY = 3.0
"""A QP's predicted cost per outer iteration = this x the median of its recent ones (room
for a slower solve than the typical; see `WorkCost.add_cut` for a non-converging one)."""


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


class WorkCost:
    """Cost of one step (an outer QP iteration, a preparation) over the last
    `COST_WINDOW` measurements, in a preallocated ring."""

    def __init__(self, window: int = COST_WINDOW):
        self._ring = np.full(window, -math.inf)
        self._i = 0
        self._cut_s = 0.0         # the worst cost of a step of a solve cut by its cap ...
        self._cut_fresh = 0       # ... remembered for this many more measurements

    def add(self, cost_s: float) -> None:
        self._ring[self._i] = cost_s
        self._i = (self._i + 1) % len(self._ring)
        if self._cut_fresh:
            self._cut_fresh -= 1
            if not self._cut_fresh:
                self._cut_s = 0.0

    def add_cut(self, cost_s: float) -> None:
        """A solve ended at its cap: its steps cost `cost_s` each. A QP that does not
        converge refactorises every outer iteration (measured 7-11x the median cost of a
        normal one on track-A and the aperture), more than COST_SAFETY covers; so for the
        next window of solves the cap counts with this cost, and such a QP overruns its
        share once, not every cycle."""
        self.add(cost_s)
        self._cut_s = max(self._cut_s, cost_s)
        self._cut_fresh = len(self._ring)

    @property
    def known(self) -> bool:
        return bool(self._ring.max() > -math.inf)

    def worst_s(self, default_s: float = 0.0) -> float:
        w = float(self._ring.max())
        return default_s if w == -math.inf else w

    def median_s(self, default_s: float = 0.0) -> float:
        known = self._ring[self._ring > -math.inf]
        return float(np.median(known)) if known.size else default_s

    def predicted_s(self) -> float:
        """COST_SAFETY x the median recent cost: for QP iterations, whose median is robust
        to a preempted solve (one preemption in a window would otherwise cap every solve
        of the next 64 cycles: measured at load 7, 10 ms per outer iteration)."""
        return max(COST_SAFETY * self.median_s(), self._cut_s)

    def steps_within(self, deadline: Deadline, limit: int) -> int:
        """How many steps of this cost fit before `deadline`, at most `limit` (all of
        them while nothing is measured yet)."""
        if not self.known:
            return limit
        per_step = self.predicted_s()
        if per_step <= 0.0:
            return limit
        return max(0, min(limit, int(deadline.remaining_s() // per_step)))


__all__ = ["COST_SAFETY", "Deadline", "WorkCost"]
