"""The failsafe state machine of the service.

States (``Mode``) and transitions, evaluated once per control cycle::

    DISARMED --arm (MAVLink COMPONENT_ARM_DISARM or --arm), fresh valid estimate-->
        controller re-initialised at the current state, flight time 0  --> NOMINAL

    NOMINAL   controller command (the QP's first input), on the fresh valid estimate.
      QP failed                             --> FALLBACK
      estimate stale, invalid or frozen     --> LEVEL (cause: the estimate's state)
    FALLBACK  the shifted previous solution's first input, for at most N-1 failed cycles.
      QP ok                                 --> NOMINAL
      N-th consecutive failure, or a non-finite command --> LEVEL (cause: qp)
      estimate stale/invalid/frozen         --> LEVEL
    LEVEL     closed loop, `LevelRegulator` on the freshest estimate of each part of the
              state (`FreshestState`: attitude and rates from ODOMETRY while valid, else
              ATTITUDE_QUATERNION; climb rate from VFR_HUD; horizontal velocity and
              position dead-reckoned from the last valid estimate), climb rate 0, for
              `level_s` (0.5 s): the brake gain while the believed speed is above 0.5 m/s
              (its collective shaped: least leaning towards the motion, most leaning
              against it), then a hold at a point kept clear of the scenario's aperture
              wall and keep-out boxes (`clearance.py`: where the brake ended; the take-over
              point when an obstacle is near; beyond the wall at the gap's height when too
              close to stop), planned again from where the vehicle is when the way back
              to it goes through an obstacle.
      --> DESCEND
    DESCEND   the same regulator, sinking at `descent_m_s` (0.5 m/s), but not over the
              footprint of an obstacle (there it holds the height).
      the vehicle reports itself disarmed (its land detector) --> DISARMED, sending
              nothing (the vehicle has disarmed itself; a disarm of ours would matter only
              if the report were false, and stop the rotors in the air). Not in LEVEL,
              which holds the height: no land detector fires there, and on an unsigned
              link the report may be a spoofer's (docs/results/faults/heartbeat-disarm-probe)
      `descent_timeout_s` (20 s)            --> HANDOVER
    LEVEL/DESCEND without a fresh attitude from either source (never an asymmetric
              command without one)           --> HANDOVER
    HANDOVER  no commands; MAV_CMD_NAV_LAND to the autopilot once (its own command-loss
              failsafe lands the vehicle, at once instead of after its timeout).
      left only by a disarm or an explicit re-arm (the autopilot needs one as well).
    LEVEL, entered for a lost estimate, and a new valid estimate in the very next cycle
              --> NOMINAL at once (the RTI resumes with the QP it had prepared: one late or
              rejected message costs one regulated period, no re-initialisation).
    LEVEL/DESCEND recovery: in the `recovery_valid_estimates`-th (5) consecutive cycle
              with a new, fresh, valid estimate the regulator's command is still sent, then
              the controller is re-initialised at that estimate for the next cycle's flight
              time --> NOMINAL from the next cycle, holding where the vehicle is (from
              DESCEND: landing from there; `FlightPhases.failsafe_recovered`). Not after a
              stop request.

    SIGTERM while armed (`stop_requested`) --> LEVEL (no recovery), then as above; the
              service exits once DISARMED or in HANDOVER.
    any state --disarm command--> DISARMED

Every transition goes out as a STATUSTEXT (`announcement`, `commands.py`) before that
cycle's command, and the service's HEARTBEAT system_status says CRITICAL in
FALLBACK/LEVEL/DESCEND, EMERGENCY in HANDOVER.

In NOMINAL/FALLBACK a cycle without a new estimate (but a fresh one) repeats the last
command without running the controller.

An estimate is *fresh and valid* in a cycle when the last ODOMETRY from the vehicle's
system was accepted (not NaN/inf, |q| within tolerance of 1, plausible, time strictly
increasing; an estimator reset is accepted once confirmed and re-initialises the
controller, and its unconfirmed messages leave the validity as it was), is not frozen
(`freeze_repeats` identical accepted messages in a row while armed) and the newest
accepted one was read at most `stale_after_s` (config/flightctl.yaml: 0.05 s) before the
cycle started. Messages from other systems and
link-level garbage are dropped and counted but do not change the estimate's validity.

The failsafe only selects the command (model input units); the service converts it once
(`flightctl.rotors.RotorUnits.speeds_from_input`: the one finiteness check and the one clip
on the command path). A non-finite controller command is never sent: the service reports
it with `command_rejected` and flies LEVEL instead.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass

import numpy as np

from flightctl.service.config import FailsafeConfig
from flightctl.service.estimate import EstimateState


class Mode(enum.Enum):
    DISARMED = "disarmed"
    NOMINAL = "nominal"
    FALLBACK = "fallback"
    LEVEL = "level"
    DESCEND = "descend"
    HANDOVER = "handover"

    def __init__(self, value: str) -> None:
        # per member, plain attributes worked out once (they are read several times a
        # cycle; an Enum property cost ~1.5 us a read on the VM, see _NOMINAL below):
        # `failsafe`: the command is not the controller's (LEVEL, DESCEND, HANDOVER);
        # `regulated`: flown by the level-and-descend regulator (LEVEL, DESCEND)
        self.failsafe = value in ("level", "descend", "handover")
        self.regulated = value in ("level", "descend")


# The members as module constants for the failsafe's per-cycle methods: `Mode.X` goes
# through EnumType.__getattr__'s lookup hook, ~0.4 us a time on the VM (warm) against
# ~0.06 us for a module constant, and a cycle made a dozen or more.
_DISARMED, _NOMINAL, _FALLBACK = Mode.DISARMED, Mode.NOMINAL, Mode.FALLBACK
_LEVEL, _DESCEND, _HANDOVER = Mode.LEVEL, Mode.DESCEND, Mode.HANDOVER
_ESTIMATE_VALID = EstimateState.VALID


class Cause(enum.Enum):
    """Why the failsafe entered its mode (logged, sent as STATUSTEXT)."""

    ARMED = "armed"
    DISARM_COMMAND = "disarm command"
    ESTIMATE_NONE = "estimate none"
    ESTIMATE_STALE = "estimate stale"
    ESTIMATE_INVALID = "estimate invalid"
    ESTIMATE_FROZEN = "estimate frozen"
    ESTIMATE_BACK = "estimate back"
    QP_FAILED = "qp failed"
    QP_FALLBACK_EXHAUSTED = "qp failed N times in a row"
    NON_FINITE_COMMAND = "non-finite command"
    QP_OK = "qp ok"
    RECOVERED = "recovered"
    LEVELLED = "levelled"
    NO_ATTITUDE = "no fresh attitude"
    VEHICLE_DISARMED = "vehicle disarmed (touchdown)"
    DESCENT_TIMEOUT = "descent timeout"
    STOP_REQUESTED = "stop requested"
    LANDED = "on the ground"       # touchdown after a landing, or a loss while idling

    @classmethod
    def of_estimate(cls, state: EstimateState) -> Cause:
        return {EstimateState.NONE: cls.ESTIMATE_NONE, EstimateState.STALE: cls.ESTIMATE_STALE,
                EstimateState.INVALID: cls.ESTIMATE_INVALID,
                EstimateState.FROZEN: cls.ESTIMATE_FROZEN}[state]

    @property
    def estimate_lost(self) -> bool:
        """The mode was entered because the estimate went away (it may come back)."""
        return self in (Cause.ESTIMATE_NONE, Cause.ESTIMATE_STALE, Cause.ESTIMATE_INVALID,
                        Cause.ESTIMATE_FROZEN)


@dataclass(frozen=True)
class Transition:
    at_s: float
    old: Mode
    new: Mode
    cause: Cause

    def __str__(self) -> str:
        return f"{self.old.value} -> {self.new.value} ({self.cause.value})"


TRANSITIONS_KEPT = 256
"""Most recent transitions kept for the exit report (memory stays bounded)."""


@dataclass(frozen=True)
class Decision:
    """What this cycle does: run the controller's feedback; re-initialise the controller
    after sending the command (recovery); fly the regulator with this climb rate."""

    run_controller: bool
    reinitialise: bool = False
    climb_ref_m_s: float | None = None      # None: the regulator does not fly


_RUN = Decision(True)
_DO_NOT_RUN = Decision(False)
"""The two plain decisions, made once (`begin_cycle` returns one of them every cycle)."""


class Failsafe:
    """Holds the mode; the loop calls `begin_cycle`, then `after_feedback`, then `command`.

    Parameters
    ----------
    cfg : FailsafeConfig
    horizon : int
        N of the OCP: the shifted solution is used for at most N - 1 cycles.
    hover_input : float
        Model input units (rotor speed squared / input scale).
    """

    def __init__(self, cfg: FailsafeConfig, horizon: int, hover_input: float):
        self.cfg = cfg
        self.horizon = horizon
        self.hover_input = hover_input
        self.mode = Mode.DISARMED
        self.cause = Cause.DISARM_COMMAND
        self._entered_s = 0.0
        self._valid_streak = 0
        self._cycles_in_mode = 0
        self._qp_failures = 0
        self._last_command = None
        self.transitions: deque[Transition] = deque(maxlen=TRANSITIONS_KEPT)
        self.transition_count = 0
        self.stopping = False

    # -- transitions -------------------------------------------------------------------------
    def _enter(self, mode: Mode, now_s: float, cause: Cause) -> None:
        if mode is not self.mode:
            self.transitions.append(Transition(now_s, self.mode, mode, cause))
            self.transition_count += 1
            self._entered_s = now_s
            self._cycles_in_mode = 0
        self.mode, self.cause = mode, cause

    @property
    def armed(self) -> bool:
        return self.mode is not _DISARMED

    @property
    def commanding(self) -> bool:
        """Whether this mode sends actuator commands (HANDOVER does not)."""
        return self.mode is not _HANDOVER

    def arm(self, now_s: float) -> None:
        """Arm (the caller has just re-initialised the controller at a valid estimate)."""
        self._qp_failures = 0
        self._last_command = None
        self.stopping = False
        self._enter(_NOMINAL, now_s, Cause.ARMED)

    def disarm(self, now_s: float, cause: Cause = Cause.DISARM_COMMAND) -> None:
        self._enter(_DISARMED, now_s, cause)

    def stop_requested(self, now_s: float) -> None:
        """SIGTERM: level and land; no recovery to NOMINAL from here."""
        self.stopping = True
        if self.mode in (_NOMINAL, _FALLBACK):
            self._enter(_LEVEL, now_s, Cause.STOP_REQUESTED)

    def vehicle_disarmed(self, now_s: float) -> None:
        """The vehicle says it is disarmed (its land detector after our descent, or after
        its own failsafe landed it): believed in DESCEND and HANDOVER only."""
        if self.mode in (_DESCEND, _HANDOVER):
            self._enter(_DISARMED, now_s, Cause.VEHICLE_DISARMED)

    def begin_cycle(self, now_s: float, estimate: EstimateState, new: bool = True,
                    attitude_ok: bool = False) -> Decision:
        """Advance the mode for this cycle's estimate; say what to fly.

        `new`: an estimate arrived since the last cycle. A valid but repeated estimate does
        not run the controller (the reference would run ahead of a frozen state): the last
        command is repeated and the mode kept. `attitude_ok`: a fresh attitude from either
        source (the regulator can fly).
        """
        estimate_ok = estimate is _ESTIMATE_VALID
        self._cycles_in_mode += 1
        if not estimate_ok:
            self._valid_streak = 0
        elif new:
            self._valid_streak += 1
        m = self.mode
        if (m is _LEVEL and self._cycles_in_mode == 1 and self.cause.estimate_lost
                and estimate_ok and new and not self.stopping):
            # one regulated period, and a new valid estimate is back: the RTI resumes with
            # the QP it had prepared (a single late or rejected message costs one period)
            self._enter(_NOMINAL, now_s, Cause.ESTIMATE_BACK)
            return _RUN
        if m in (_DISARMED, _HANDOVER):
            return _DO_NOT_RUN
        if m in (_NOMINAL, _FALLBACK):
            if estimate_ok:
                return _RUN if new else _DO_NOT_RUN
            self._enter(_LEVEL, now_s, Cause.of_estimate(estimate))
        if not attitude_ok:
            self._enter(_HANDOVER, now_s, Cause.NO_ATTITUDE)
            return _DO_NOT_RUN
        if not self.stopping and self._valid_streak >= self.cfg.recovery_valid_estimates:
            # this cycle still sends the regulator's command; the loop re-initialises the
            # controller after sending it and calls `recovered`
            return Decision(False, reinitialise=True, climb_ref_m_s=self._climb_ref())
        if self.mode is _LEVEL and now_s - self._entered_s >= self.cfg.level_s:
            self._enter(_DESCEND, now_s, Cause.LEVELLED)
        elif (self.mode is _DESCEND
              and now_s - self._entered_s >= self.cfg.descent_timeout_s):
            self._enter(_HANDOVER, now_s, Cause.DESCENT_TIMEOUT)
            return _DO_NOT_RUN
        return Decision(False, climb_ref_m_s=self._climb_ref())

    def hand_over(self, now_s: float) -> None:
        """No fresh attitude for the regulator: the autopilot's failsafe takes over."""
        if self.mode.regulated:
            self._enter(_HANDOVER, now_s, Cause.NO_ATTITUDE)

    def _climb_ref(self) -> float:
        return 0.0 if self.mode is _LEVEL else -self.cfg.descent_m_s

    def recovered(self, now_s: float) -> None:
        """The controller was re-initialised at a valid estimate: NOMINAL from next cycle."""
        self._qp_failures = 0
        self._enter(_NOMINAL, now_s, Cause.RECOVERED)

    def after_feedback(self, now_s: float, qp_ok: bool) -> None:
        """Account for the QP status of the feedback that just ran."""
        if qp_ok:
            self._qp_failures = 0
            if self.mode is _FALLBACK:
                self._enter(_NOMINAL, now_s, Cause.QP_OK)
            return
        self._qp_failures += 1
        if self._qp_failures >= self.horizon:
            self._enter(_LEVEL, now_s, Cause.QP_FALLBACK_EXHAUSTED)
        elif self.mode is not _FALLBACK:
            self._enter(_FALLBACK, now_s, Cause.QP_FAILED)

    def command_rejected(self, now_s: float) -> None:
        """The controller's command was not finite: the regulator flies instead."""
        self._enter(_LEVEL, now_s, Cause.NON_FINITE_COMMAND)

    # -- the command of this cycle --------------------------------------------------------
    def command(self, u_controller, u_regulator=None) -> tuple[list[float], bool] | None:
        """The rotor command (model units, 4) and armed flag for this cycle's mode, or None
        (HANDOVER, DISARMED by the vehicle's report, or LEVEL/DESCEND without a regulator
        command): send nothing.

        `u_controller` is the controller's u (or None when it did not run); it is passed on
        as is in NOMINAL/FALLBACK (the service checks and clips it once). `u_regulator` is
        the level-and-descend command for LEVEL/DESCEND.
        """
        m = self.mode
        if m is _DISARMED:
            return None if self.cause is Cause.VEHICLE_DISARMED else ([0.0] * 4, False)
        if m is _HANDOVER:
            return None
        if m.regulated:
            return None if u_regulator is None else ([float(v) for v in u_regulator], True)
        if u_controller is not None:
            if (type(u_controller) is np.ndarray and u_controller.ndim == 1
                    and u_controller.dtype.char == "d"):
                return u_controller.tolist(), True     # the same floats, without a loop
            return [float(v) for v in u_controller], True
        if self._last_command is not None:     # fresh estimate, not a new one
            return list(self._last_command), True
        return [self.hover_input] * 4, True

    def sent(self, u) -> None:
        """The command `u` (finite, model units) went out: a cycle without a new estimate
        repeats it."""
        self._last_command = list(u)


# -- announcements on the link (STATUSTEXT) ----------------------------------------------------

ANNOUNCEMENT_PREFIX = "flightctl "


def announcement(mode: Mode, cause: str) -> str:
    """The STATUSTEXT sent on every transition: ``flightctl <mode>: <cause>``."""
    return f"{ANNOUNCEMENT_PREFIX}{mode.value}: {cause}"


def parse_announcement(text: str) -> tuple[str, bool] | None:
    """(mode, whether it is a failsafe mode) of an `announcement`, else None."""
    if not text.startswith(ANNOUNCEMENT_PREFIX) or ":" not in text:
        return None
    name = text[len(ANNOUNCEMENT_PREFIX):].split(":", 1)[0]
    try:
        return name, Mode(name).failsafe
    except ValueError:
        return None
