"""The service's view of the vehicle's state estimate: the newest accepted ODOMETRY and
whether it is usable in this cycle.

`EstimateTracker` passes every ODOMETRY through the gate (`hw_interface.odometry
.OdometryFilter`); only accepted estimates are kept. The estimate of a cycle is

* NONE     no estimate accepted yet;
* INVALID  the last ODOMETRY from the vehicle's system was rejected (NaN, bad quaternion,
           implausible values, time going backwards or jumping ahead);
* FROZEN   while armed, the last `freeze_repeats` accepted ones repeated the one before
           exactly (time advancing, values identical: a stuck estimator; a real estimate's
           own noise never repeats all 13 values);
* STALE    the newest accepted one was read more than `stale_after_s` before the cycle;
* VALID    otherwise.

Messages from other systems, and from other components of the vehicle's system than the
one whose estimates were accepted, are counted but do not change the validity (a stranger
on the bus cannot make our estimate invalid: a flood of bad ODOMETRY spoofed from another
component flew LEVEL and DESCEND while the genuine stream was fine; if the estimator
itself stops, its estimate goes STALE after `stale_after_s`). An estimator reset (or a
re-anchored time base, see `OdometryFilter`) is accepted and sets `reinitialise`: the
loop re-initialises the controller at that estimate before it next runs it. Two streams
with the vehicle's id and different reset counters that interleave (the gate keeps the one
it accepted first: in flight the incumbent, before arming maybe a spoofer's, which the
genuine stream cannot displace while it lasts) are counted and logged; any message of an
unconfirmed reset makes the tracker `conflicted`: arming is refused until there has been
none for STREAM_CONFLICT_HOLD_S.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable

from flightctl.service.plausibility import plausibility_for
from hw_interface._mavlink import mavlink
from hw_interface.odometry import OdometryFilter, Plausibility, Rejected, StateEstimate
from hw_interface.reject import RejectReason

log = logging.getLogger("flightctl.serve")

_ODOMETRY_ID = mavlink.MAVLINK_MSG_ID_ODOMETRY

REJECT_LOG_INTERVAL_S = 1.0
"""At most one warning per reject reason per interval (a flood must not flood the log)."""

STREAM_CONFLICT_HOLD_S = 1.0
"""Arming is refused until this long after the last ODOMETRY of the vehicle's system with
another reset counter than the accepted one (`conflicted`): the gate keeps the stream it
accepted first, and before arming that may be a spoofer's (a genuine reset pre-arm costs
this wait too)."""


class EstimateState(enum.Enum):
    NONE = "none"
    VALID = "valid"
    STALE = "stale"
    INVALID = "invalid"
    FROZEN = "frozen"


_VALID = EstimateState.VALID
"""(A module constant: read every cycle, and `EstimateState.VALID` is a slow lookup, see
`flightctl.service.failsafe`.)"""


class EstimateTracker:
    """Newest accepted estimate, when it was read, and whether the vehicle's last ODOMETRY
    was accepted.

    Parameters
    ----------
    gate : OdometryFilter
    stale_after_s : float
        An estimate older than this (loop clock) is STALE.
    clock : callable
        Monotonic seconds, for rate-limiting the reject warnings.
    """

    def __init__(self, gate: OdometryFilter, stale_after_s: float,
                 clock: Callable[[], float], freeze_repeats: int = 2):
        self.gate = gate
        self.stale_after_s = stale_after_s
        self.freeze_repeats = freeze_repeats
        self._watch_freeze = False       # on while armed: a vehicle at rest may repeat
        self._repeats = 0
        self._clock = clock
        self.estimate: StateEstimate | None = None
        self.read_s = -math.inf          # loop clock of the newest accepted estimate
        self.read_perf_s = 0.0           # perf_counter of the same, for the latency
        self.new = False                 # accepted since the last `consumed()`
        self.reinitialise = False        # a new time base: re-initialise the controller
        self._vehicle_ok = True
        self._component: int | None = None   # of the accepted estimates' stream
        self.last_reject: RejectReason | None = None
        self._reject_logged_s: dict[RejectReason, float] = {}
        self._conflict_read_s = -math.inf   # loop clock of the last unconfirmed reset
        self._conflict_logged_s = -math.inf

    def on_odometry(self, msg, read_s: float, read_perf_s: float) -> bool:
        """Pass one ODOMETRY through the gate; return whether it came from the vehicle."""
        gate = self.gate
        interleaved = gate.interleaved_resets
        result = gate.process(msg, read_s)
        if gate.interleaved_resets != interleaved:
            self._warn_interleaved(msg.reset_counter)
        if isinstance(result, StateEstimate):
            # on lists: np.array_equal cost ~10x as much for 13 values (NaN cannot be here)
            if self.estimate is not None and result.values == self.estimate.values:
                self._repeats += 1
            else:
                self._repeats = 0
            if result.new_time_base:
                log.warning("estimator time base reset (t = %.6f s, reset_counter %d): the "
                            "controller is re-initialised at the new estimate",
                            result.time_s, result.reset_counter)
                self.reinitialise = True
            self.estimate = result
            self.read_s, self.read_perf_s = read_s, read_perf_s
            self.new = True
            self._vehicle_ok = True
            self._component = msg.get_srcComponent()
            return True
        assert isinstance(result, Rejected)
        self._warn(result)
        if result.reason is RejectReason.WRONG_SYSTEM:
            return False
        if result.reason is RejectReason.RESET_UNCONFIRMED:
            # held, not bad: a genuine reset ends the old stream, whose estimate then goes
            # stale on its own; a spoofer's must not make the genuine estimate invalid.
            # Before arming it is a conflict: the stream accepted first may be a spoofer's
            self._conflict_read_s = read_s
            return True
        if self._component is not None and msg.get_srcComponent() != self._component:
            return True
        self._vehicle_ok = False
        self.last_reject = result.reason
        return True

    def conflicted(self, now_s: float) -> bool:
        """An ODOMETRY of an unconfirmed reset (another reset counter than the accepted
        stream's) within the last STREAM_CONFLICT_HOLD_S (loop clock): no arming."""
        return now_s - self._conflict_read_s < STREAM_CONFLICT_HOLD_S

    def _warn_interleaved(self, accepted_counter: int) -> None:
        # (the conflict itself is timed by the unconfirmed messages, which come with it)
        now = self._clock()
        if now - self._conflict_logged_s >= REJECT_LOG_INTERVAL_S:
            self._conflict_logged_s = now
            log.warning("two ODOMETRY streams with the vehicle's id interleave (kept: "
                        "reset_counter %d; a spoofer or a second estimator): no arming until "
                        "the other has stopped for %g s; total %d", accepted_counter,
                        STREAM_CONFLICT_HOLD_S, self.gate.interleaved_resets)

    def precheck(self, msgs) -> None:
        """In the slack before a cycle: the gate's checks that need no local time
        (`OdometryFilter.precheck`) of the newest early-decoded ODOMETRY of the vehicle's
        system among `msgs` (`MavlinkLink.prefetch`); the cycle's `on_odometry` of that
        very message then has only the time checks left."""
        gate = self.gate
        vehicle = gate.vehicle_system_id
        for msg in reversed(msgs):
            if msg.id == _ODOMETRY_ID and msg.get_srcSystem() == vehicle:
                gate.precheck(msg)
                return

    def state(self, now_s: float) -> tuple[EstimateState, float | None]:
        """This cycle's estimate state and its age [s] (None without an estimate)."""
        if self.estimate is None:
            return EstimateState.NONE, None
        age_s = now_s - self.read_s
        if not self._vehicle_ok:
            return EstimateState.INVALID, age_s
        if self.frozen:
            return EstimateState.FROZEN, age_s
        if age_s > self.stale_after_s:
            return EstimateState.STALE, age_s
        return _VALID, age_s

    @property
    def repeated(self) -> bool:
        """The newest accepted estimate repeats the one before (a freeze, maybe not yet
        confirmed): not a new fix for the dead reckoning."""
        return self._repeats > 0

    @property
    def frozen(self) -> bool:
        return self._watch_freeze and self._repeats >= self.freeze_repeats

    def watch_freeze(self, on: bool) -> None:
        """Freeze detection on (armed: repeats counted from now) or off."""
        if on and not self._watch_freeze:
            self._repeats = 0
        self._watch_freeze = on

    def consumed(self) -> None:
        """The cycle has used the newest estimate (the next one is `new` again)."""
        self.new = False

    def _warn(self, rej: Rejected) -> None:
        now = self._clock()
        if now - self._reject_logged_s.get(rej.reason, -math.inf) >= REJECT_LOG_INTERVAL_S:
            self._reject_logged_s[rej.reason] = now
            log.warning("odometry rejected: %s (%s); total %d", rej.reason.value, rej.detail,
                        self.gate.reject_counts[rej.reason])


def plausibility_from(cfg, vehicle) -> Plausibility:
    """The gate's limits from the service's `estimate` section (`EstimateConfig`) and the
    vehicle's physics (`flightctl.service.plausibility`)."""
    return plausibility_for(cfg, vehicle)
