"""The failsafe state machine of the service.

States (``Mode``) and transitions, evaluated once per control cycle::

    DISARMED --arm (MAVLink COMPONENT_ARM_DISARM or --arm), fresh valid estimate-->
        controller re-initialised at the current state, flight time 0  --> NOMINAL

    NOMINAL   controller command (the QP's first input).
      QP failed            --> FALLBACK
      estimate stale/invalid --> HOLD (cause: estimate)
    FALLBACK  the shifted previous solution's first input (what `feedback` returns on a
              failed QP), for at most N-1 consecutive failed cycles.
      QP ok                --> NOMINAL
      N-th consecutive failure, or a non-finite / rejected command --> HOLD (cause: qp)
      estimate stale/invalid --> HOLD (cause: estimate)
    HOLD      the last command sent in NOMINAL/FALLBACK, for `hold_periods` cycles (1).
      cause estimate, and a fresh valid estimate is back --> NOMINAL (the RTI resumes with
                                                            the QP it had prepared)
      otherwise, after hold_periods --> HOVER
    HOVER     open-loop hover from the nominal model: u = hover_input on every rotor,
              for `hover_s` (0.2 s).
      --> DESCENT
    DESCENT   open-loop reduced thrust, u = descent_thrust_fraction * hover_input (0.9),
              for at most `descent_timeout_s` (3 s).
      timeout --> DISARMED (rotors 0, disarmed; re-arming is needed)
    HOVER/DESCENT recovery: in the `recovery_valid_estimates`-th (5) consecutive cycle with
              a fresh valid estimate, the ladder command is still sent, then the controller
              is re-initialised at that estimate for the next cycle's flight time (a full
              Gauss-Newton solve, tens to ~200 ms: the loop skips those periods)
              --> NOMINAL from the next cycle.

    any state --disarm command--> DISARMED

In NOMINAL/FALLBACK a cycle without a new estimate (but a fresh one) repeats the last
command without running the controller.

An estimate is *fresh and valid* in a cycle when the last ODOMETRY from the vehicle's
system was accepted (not NaN/inf, |q| within tolerance of 1, time strictly increasing, no
estimator reset) and the newest accepted one was read at most `stale_after_s` (0.1 s)
before the cycle started. Messages from other systems and link-level garbage are dropped
and counted but do not change the estimate's validity.

The failsafe only selects the command (model input units); the service converts it once
(`flightctl.rotors.RotorUnits.speeds_from_input`: the one finiteness check and the one clip
on the command path). A non-finite controller command is never sent: the service reports
it with `command_rejected` and sends the ladder's command instead (HOLD, cause
NON_FINITE_COMMAND). HOLD repeats the last command that was actually sent (`sent`).
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass

from flightctl.service.config import FailsafeConfig
from flightctl.service.estimate import EstimateState


class Mode(enum.Enum):
    DISARMED = "disarmed"
    NOMINAL = "nominal"
    FALLBACK = "fallback"
    HOLD = "hold"
    HOVER = "hover"
    DESCENT = "descent"

    @property
    def failsafe(self) -> bool:
        """Whether the command is not the controller's (HOLD, HOVER, DESCENT)."""
        return self in (Mode.HOLD, Mode.HOVER, Mode.DESCENT)


class Cause(enum.Enum):
    """Why the failsafe entered its mode (logged, sent as STATUSTEXT)."""

    ARMED = "armed"
    DISARM_COMMAND = "disarm command"
    ESTIMATE_NONE = "estimate none"
    ESTIMATE_STALE = "estimate stale"
    ESTIMATE_INVALID = "estimate invalid"
    ESTIMATE_BACK = "estimate back"
    QP_FAILED = "qp failed"
    QP_FALLBACK_EXHAUSTED = "qp failed N times in a row"
    NON_FINITE_COMMAND = "non-finite command"
    QP_OK = "qp ok"
    RECOVERED = "recovered"
    DESCENT_TIMEOUT = "descent timeout"

    @classmethod
    def of_estimate(cls, state: EstimateState) -> Cause:
        return {EstimateState.NONE: cls.ESTIMATE_NONE, EstimateState.STALE: cls.ESTIMATE_STALE,
                EstimateState.INVALID: cls.ESTIMATE_INVALID}[state]

    @property
    def estimate_lost(self) -> bool:
        """The mode was entered because the estimate went away (it may come back)."""
        return self in (Cause.ESTIMATE_NONE, Cause.ESTIMATE_STALE, Cause.ESTIMATE_INVALID)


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


@dataclass
class Decision:
    """What this cycle does: run the controller's feedback; re-initialise the controller
    after sending the command (recovery)."""

    run_controller: bool
    reinitialise: bool = False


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
        self._cycles_in_mode = 0
        self._valid_streak = 0
        self._qp_failures = 0
        self._last_command = None
        self.transitions: deque[Transition] = deque(maxlen=TRANSITIONS_KEPT)
        self.transition_count = 0

    # -- transitions -------------------------------------------------------------------------
    def _enter(self, mode: Mode, now_s: float, cause: Cause) -> None:
        if mode is not self.mode:
            self.transitions.append(Transition(now_s, self.mode, mode, cause))
            self.transition_count += 1
        self.mode, self.cause = mode, cause
        self._entered_s = now_s
        self._cycles_in_mode = 0

    @property
    def armed(self) -> bool:
        return self.mode is not Mode.DISARMED

    def arm(self, now_s: float) -> None:
        """Arm (the caller has just re-initialised the controller at a valid estimate)."""
        self._qp_failures = 0
        self._last_command = None
        self._enter(Mode.NOMINAL, now_s, Cause.ARMED)

    def disarm(self, now_s: float, cause: Cause = Cause.DISARM_COMMAND) -> None:
        self._enter(Mode.DISARMED, now_s, cause)

    def begin_cycle(self, now_s: float, estimate: EstimateState, new: bool = True) -> Decision:
        """Advance the mode for this cycle's estimate; say whether to run the controller.

        `new`: an estimate arrived since the last cycle. A valid but repeated estimate does
        not run the controller (the reference would run ahead of a frozen state): the last
        command is repeated and the mode kept.
        """
        self._cycles_in_mode += 1
        estimate_ok = estimate is EstimateState.VALID
        if not estimate_ok:
            self._valid_streak = 0
        elif new:
            self._valid_streak += 1
        m = self.mode
        if m is Mode.DISARMED:
            return Decision(False)
        if m in (Mode.NOMINAL, Mode.FALLBACK):
            if estimate_ok:
                return Decision(new)
            self._enter(Mode.HOLD, now_s, Cause.of_estimate(estimate))
            return Decision(False)
        if m is Mode.HOLD:
            if estimate_ok and self.cause.estimate_lost:
                self._enter(Mode.NOMINAL, now_s, Cause.ESTIMATE_BACK)
                return Decision(True)
            if self._cycles_in_mode >= self.cfg.hold_periods:
                self._enter(Mode.HOVER, now_s, self.cause)
            m = self.mode
        if m in (Mode.HOVER, Mode.DESCENT):
            if self._valid_streak >= self.cfg.recovery_valid_estimates:
                # this cycle still sends the ladder command; the loop re-initialises the
                # controller after sending it and calls `recovered`
                return Decision(False, reinitialise=True)
            if m is Mode.HOVER and now_s - self._entered_s >= self.cfg.hover_s:
                self._enter(Mode.DESCENT, now_s, self.cause)
            elif m is Mode.DESCENT and now_s - self._entered_s >= self.cfg.descent_timeout_s:
                self._enter(Mode.DISARMED, now_s, Cause.DESCENT_TIMEOUT)
        return Decision(False)

    def recovered(self, now_s: float) -> None:
        """The controller was re-initialised at a valid estimate: NOMINAL from next cycle."""
        self._qp_failures = 0
        self._enter(Mode.NOMINAL, now_s, Cause.RECOVERED)

    def after_feedback(self, now_s: float, qp_ok: bool) -> None:
        """Account for the QP status of the feedback that just ran."""
        if qp_ok:
            self._qp_failures = 0
            if self.mode is Mode.FALLBACK:
                self._enter(Mode.NOMINAL, now_s, Cause.QP_OK)
            return
        self._qp_failures += 1
        if self._qp_failures >= self.horizon:
            self._enter(Mode.HOLD, now_s, Cause.QP_FALLBACK_EXHAUSTED)
        elif self.mode is not Mode.FALLBACK:
            self._enter(Mode.FALLBACK, now_s, Cause.QP_FAILED)

    def command_rejected(self, now_s: float) -> None:
        """The controller's command was not finite: fall into the ladder."""
        self._enter(Mode.HOLD, now_s, Cause.NON_FINITE_COMMAND)

    # -- the command of this cycle --------------------------------------------------------
    def command(self, u_controller) -> tuple[list[float], bool]:
        """The rotor command (model units, 4) and armed flag for this cycle's mode.

        `u_controller` is the controller's u (or None when it did not run); it is passed on
        as is in NOMINAL/FALLBACK (the service checks and clips it once).
        """
        m = self.mode
        if m is Mode.DISARMED:
            return [0.0] * 4, False
        if m in (Mode.NOMINAL, Mode.FALLBACK) and u_controller is not None:
            return [float(v) for v in u_controller], True
        if m in (Mode.NOMINAL, Mode.FALLBACK, Mode.HOLD) and self._last_command is not None:
            return list(self._last_command), True
        if m is Mode.DESCENT:
            return [self.cfg.descent_thrust_fraction * self.hover_input] * 4, True
        return [self.hover_input] * 4, True

    def sent(self, u) -> None:
        """The command `u` (finite, model units) went out: HOLD repeats it."""
        self._last_command = list(u)
