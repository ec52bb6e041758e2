"""`flightctl serve`: the controller in a fixed-rate loop over MAVLink.

`Service` is a thin loop over parts handed to it (`ServiceParts`: controller, link,
estimate tracker, failsafe, command output, clock, sinks); `build_service` is the one
factory that builds them from the configuration. One cycle, at absolute deadlines
t_k = t_0 + k * period (no drift; missed deadlines are skipped, not caught up):

0. in the slack, PREFETCH_BEFORE_S before the deadline: read and check what has arrived
   (`MavlinkLink.prefetch`; of the newest-only kinds the newest so far per sender is
   decoded, and the gate makes the checks of its ODOMETRY that need no local time,
   `OdometryFilter.precheck`; the cycle uses both only if nothing newer came);
1. poll the link (non-blocking; of ODOMETRY and ATTITUDE_QUATERNION only the newest valid
   one per sender is decoded), pass ODOMETRY through the estimate tracker (only accepted
   estimates reach the controller), handle COMPONENT_ARM_DISARM, the vehicle's HEARTBEAT
   (its armed flag: touchdown after our descent);
2. failsafe decision for the estimate (see `flightctl.service.failsafe`);
3. feedback phase (QP) on the newest estimate, if the mode runs the controller, or the
   level-and-descend regulator (`flightctl.service.degraded`) in LEVEL/DESCEND;
4. a STATUSTEXT per failsafe transition (MAV_CMD_NAV_LAND on a hand-over), then the command
   out (`flightctl.service.output`: checked and clipped once, never non-finite; none in
   HANDOVER);
5. only then what the command did not need: the command sent joins the degraded mode's
   inputs (ATTITUDE_QUATERNION / VFR_HUD, the accepted estimates), which are applied only
   when its state is read (`_degraded_mode`: a cycle that may regulate, before its
   command; `degraded.PendingInputs`); heartbeat from the loop itself (a hung loop stops
   it; system_status from the mode);
6. preparation phase for the next deadline;
7. per-cycle record to the sinks, the next cycle's budget (`_plan_budget`), systemd
   watchdog, garbage collection in the slack.

Flight phases (`flightctl.service.phases`, beside the failsafe) choose what the controller
tracks: `Service` installs their reference and floor into the RTI, judges phase commands
and SET_POSITION_TARGET_LOCAL_NED with them, sends idle rotors on the ground (no QP),
disarms on touchdown, and puts the phase in the heartbeat's custom_mode. A ground
station's link (`link.gcs_device`) is polled each cycle for commands and setpoints only;
it gets heartbeats, status texts and its own acks, never the actuator stream.

In lockstep mode (tests) the loop does not follow the wall clock: a cycle starts when the
next estimate arrives and its time is virtual, k * period (`VirtualClock`).
"""

from __future__ import annotations

import logging
import math
import select
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightctl import load_scenario, make_controller
from flightctl.cli_common import INTERRUPTED_EXIT
from flightctl.config import ConfigError
from flightctl.controllers import Controller
from flightctl.deadline import Deadline, ShareDeadline, WorkCost
from flightctl.estimation import make_estimator
from flightctl.model import hover_state
from flightctl.provenance import provenance
from flightctl.qp import SolveStatus
from flightctl.rotors import NonFiniteCommand, RotorUnits
from flightctl.scenario import Scenario
from flightctl.service import command_frame, rt
from flightctl.service.adaptive import EstimatorFeed
from flightctl.service.clearance import Clearance
from flightctl.service.clock import MonotonicClock, VirtualClock
from flightctl.service.commands import CommandHandler, Request, heartbeat_fields
from flightctl.service.config import ServiceConfig
from flightctl.service.degraded import DegradedMode, PendingInputs
from flightctl.service.estimate import EstimateState, EstimateTracker, plausibility_from
from flightctl.service.failsafe import Cause, Failsafe, Mode, announcement
from flightctl.service.handle_c import compiled_handler
from flightctl.service.notify import Notifier
from flightctl.service.output import CommandOutput
from flightctl.service.phases import FAILSAFE_ALLOWS, FlightPhases, Mission, Phase, Refusal
from flightctl.service.sinks import CycleLogSink
from flightctl.service.stats import CycleRecord, LoopStats, format_summary
from hw_interface._mavlink import mavlink
from hw_interface.actuators import ActuatorOutput
from hw_interface.autopilot import AttitudeContinuity, ClimbContinuity
from hw_interface.link import MavlinkLink
from hw_interface.odometry import OdometryFilter
from hw_interface.setpoint import SetpointRejected, decode_setpoint, decode_waypoints
from hw_interface.signing import KeyFileError, SigningConfig, TimestampFileError

log = logging.getLogger("flightctl.serve")

IN_FLIGHT_INIT_ITERATIONS = 5
"""Gauss-Newton iterations of a (re-)initialisation inside a cycle (~1.5 ms each)."""

LOCKSTEP_WAIT_S = 1.0
"""Lockstep: wall time to wait for the next estimate before the cycle runs without one."""

LOCKSTEP_STEP_GAP_S = 0.002
"""Lockstep: a vehicle step's messages go out back to back; a gap this long ends the step."""

PREFETCH_BEFORE_S = 0.001
"""The loop reads the link this long before a deadline (`MavlinkLink.prefetch`): what
came during the period is read in the slack, and the cycle, which starts from it, reads
only the rest (a cold read of a period's datagrams cost ~0.1-0.2 ms, between the estimate
and the command)."""

POLL_MAX_MESSAGES = 256
"""Messages read per poll: a flood cannot stall the loop; the rest waits a cycle."""

RESERVE_QUANTILE = 0.98
"""The feedback leaves room for the rest of the cycle (the preparation, the records): this
quantile of that rest's recent thread CPU times (`flightctl.deadline`)."""

RESERVE_FACTOR = 1.5
"""An initialisation inside a cycle leaves room for the cycle's feedback: this x the
feedback's recent median."""

SOLVE_SHARE = 2.0
"""A feedback always gets this x its median time, even in a cycle already past its budget."""

NEWEST_ONLY = frozenset({mavlink.MAVLINK_MSG_ID_ODOMETRY,
                         mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION})
"""Only the newest ODOMETRY and ATTITUDE_QUATERNION per sender and cycle are decoded (the
older ones are counted): a cycle uses only the newest of each (the estimate, the degraded
mode's attitude), and the autopilot sends both at 200 Hz, 4 a cycle."""

GCS_MESSAGES = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED",
                          "TRAJECTORY_REPRESENTATION_WAYPOINTS"})
"""What the loop takes from a ground station's link (no estimates, no vehicle state)."""

REFUSED_SETPOINT_TEXT_S = 1.0
"""A STATUSTEXT per refused setpoint at most this often (a stream must not flood it)."""

# Enum members as module constants for `cycle` (each `Mode.X` goes through
# EnumType.__getattr__'s lookup hook, ~0.4 us on the VM; see `flightctl.service.failsafe`)
_VALID = EstimateState.VALID
_CONTROLLER_MODES = (Mode.NOMINAL, Mode.FALLBACK)
_DEADLINE = SolveStatus.DEADLINE
_IDLE = Phase.IDLE


@dataclass
class ServiceParts:
    """What the loop works with; `build_service` makes them from the configuration, unit
    tests hand in fakes (a link with `poll`/`send`/`send_heartbeat_if_due`/`mav`, a clock
    with `now_s`/`perf_s`/`cpu_s`)."""

    controller: Controller
    link: MavlinkLink
    tracker: EstimateTracker
    failsafe: Failsafe
    output: CommandOutput
    clock: MonotonicClock | VirtualClock
    commands: CommandHandler
    sinks: list = field(default_factory=list)
    notifier: Notifier = field(default_factory=lambda: Notifier({}))
    gc: rt.GcPolicy = field(default_factory=lambda: rt.GcPolicy(False))
    initial_state: np.ndarray | None = None   # where the controller is first initialised
    scenario_name: str = ""
    degraded: DegradedMode | None = None      # None: no regulator, LEVEL hands over at once
    phases: FlightPhases | None = None        # None: the scenario from arming, no commands
    gcs_link: MavlinkLink | None = None       # a ground station's own endpoint
    estimator_feed: EstimatorFeed | None = None   # with the controller's estimator


class Service:
    """The onboard loop over `parts`. `run()` returns the process exit code."""

    def __init__(self, cfg: ServiceConfig, parts: ServiceParts, *, arm: bool = False,
                 lockstep: bool = False, duration_s: float | None = None,
                 rt_apply=rt.apply):
        self.cfg = cfg
        self.parts = parts
        self.controller = parts.controller
        self.link = parts.link
        self.tracker = parts.tracker
        self.failsafe = parts.failsafe
        self.output = parts.output
        self.clock = parts.clock
        self.commands = parts.commands
        self._announced = 0
        self.sinks = list(parts.sinks)
        self.notifier = parts.notifier
        self.gc = parts.gc
        self.degraded = parts.degraded
        self.period_s = cfg.period_s
        self.lockstep = lockstep
        self.duration_s = duration_s
        self.stats = LoopStats(self.period_s, cfg.realtime.overrun_fraction)
        self._rt_apply = rt_apply
        self._arm_requested = arm
        self._disarm_requested = False
        self._stop_requested = False
        self._vehicle_disarmed = False
        self._vehicle_failsafe = False
        self._lockstep_step_t = -math.inf
        self._lockstep_unstamped = False
        self._running = True
        self.interrupted = False   # stopped by SIGINT (Ctrl-C): the command exits 130
        self._print_stats = False
        self._arm_tick_s = 0.0
        self._watchdog_last = -math.inf
        self._watchdog_clean = True
        self.rt_status: dict = {}
        self.skipped_periods = 0
        self.phases = parts.phases
        self.gcs_link = parts.gcs_link
        self._phases_announced = 0
        self._last_u: list[float] | None = None      # the last armed command sent
        self.setpoint_counts = {"accepted": 0, "refused": 0, "not ours": 0}
        self._refused_text = ("", -math.inf)
        # (failsafe mode, phase, system_status, base_mode, custom_mode) of the last heartbeat
        # fields worked out (`cycle`)
        self._heartbeat: tuple = (None, None, 0, 0, 0)
        # the degraded mode's inputs, applied when its state is read (`_degraded_mode`)
        self._for_degraded = (PendingInputs(self.degraded) if self.degraded is not None
                              else None)
        # the autopilot's telemetry judged on arrival, in order: what a spoofer interleaves
        # must not become what the regulator flies on (`AttitudeContinuity`,
        # `ClimbContinuity`)
        self._telemetry_streams = {}
        if self.degraded is not None:
            limits, state = self.degraded.limits, self.degraded.state
            self._telemetry_streams = {
                "ATTITUDE_QUATERNION": AttitudeContinuity(
                    limits.angular_rate_max_rad_s, limits.attitude_noise_rad, state.fresh_s),
                "VFR_HUD": ClimbContinuity(limits, state.height_fresh_s, cfg.period_s)}
        self.telemetry_discontinuous = dict.fromkeys(self._telemetry_streams, 0)
        # the usual messages of the vehicle's link handled in C (`_handle`), or None
        self._fast_handle = compiled_handler(
            self.tracker, self._for_degraded, self._telemetry_streams.get("ATTITUDE_QUATERNION"),
            self._telemetry_streams.get("VFR_HUD"), cfg.link.vehicle_system_id)
        if self.phases is not None:
            self.controller.rti.reference = self.phases.reference
            self.controller.rti.stage_floor = self.phases.stage_floor
            self.commands.phase_judge = self._phase_request
        self.commands.in_flight = self._in_flight
        if self.gcs_link is not None:
            self.commands.extra_links.append(self.gcs_link)
        # the cycle budget (real time only: lockstep cycles are not on the wall's clock);
        # the feedback must end early enough for the rest of the cycle, measured
        self._after_feedback = WorkCost()    # thread CPU s of the cycle after its feedback
        self._feedback = WorkCost()          # s of a successful feedback
        self._room_s = self._share_s = 0.0   # the next feedback's (`_plan_budget`)
        self._whole_budget = True            # the next feedback follows an initialisation
        # pre-warming (`_prewarm`): the estimate the controller is initialised for arming
        # at, None once anything else used it
        self._prewarmed_x: np.ndarray | None = None
        self._prewarm_tick_s = -math.inf
        self.budget_s = None if lockstep else cfg.cycle_budget_s
        self.deadline_failures = 0

    @property
    def budget_s(self) -> float | None:
        """The cycle budget [s] (None: none, lockstep)."""
        return self._budget_s

    @budget_s.setter
    def budget_s(self, value: float | None) -> None:
        self._budget_s = value
        if value is not None:
            self._plan_budget()

    # -- setup --------------------------------------------------------------------------
    def start(self) -> None:
        """Real-time measures, then the slow initialisation (the first prepared QP)."""
        self.rt_status = self._rt_apply(self.cfg.realtime)
        t0 = time.perf_counter()
        x0 = self.parts.initial_state
        self.controller.initialize(x0 if x0 is not None else np.zeros(13), 0.0)
        log.info("controller %s N=%d initialised in %.1f ms; at %.0f Hz on %s",
                 self.controller.kind, self.controller.N, (time.perf_counter() - t0) * 1e3,
                 self.cfg.rate_hz, self.cfg.link.device)
        if self.cfg.realtime.prewarm_every_s > 0 and x0 is not None:
            self._prewarm(np.asarray(x0, dtype=float))   # the stand is the start pose
        self.gc.settle()       # the one full collection: here, not inside the arming cycle
        self.notifier.ready(f"ready, {self.controller.kind} at {self.cfg.rate_hz:g} Hz")
        print(f"flightctl serve: READY {self.controller.kind} N={self.controller.N} "
              f"{self.cfg.rate_hz:g} Hz {self.parts.scenario_name} on {self.cfg.link.device}"
              f"{' (lockstep)' if self.lockstep else ''}", flush=True)

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGTERM, lambda *_: self.stop())
        signal.signal(signal.SIGINT, lambda *_: self.stop(interrupted=True))
        signal.signal(signal.SIGUSR1, lambda *_: setattr(self, "_print_stats", True))

    def stop(self, interrupted: bool = False) -> None:
        """SIGTERM/SIGINT: while armed and commanding, level and land first (the loop
        ends once DISARMED or handed over); a second signal, or disarmed: stop now.
        `interrupted` (SIGINT, Ctrl-C): the command exits 130."""
        self.interrupted |= interrupted
        fs = self.failsafe
        if fs.armed and fs.commanding and not self._stop_requested and not fs.stopping:
            self._stop_requested = True
        else:
            self._running = False

    # -- receiving ----------------------------------------------------------------------
    def _handle(self, msgs, read_s: float, read_perf_s: float, origin=None) -> bool:
        """Process received messages (from the ground station's link if `origin` is it);
        return whether any vehicle ODOMETRY was among them. The usual ones of the
        vehicle's link in one compiled call (`flightctl.service.handle_c`: the same checks
        and state as `_handle_one`), which leaves every other one to `_handle_one`."""
        fast = self._fast_handle
        if (fast is None or origin is not None or msgs.__class__ is not list
                or read_s.__class__ is not float or fast[1][0] is not self.tracker
                or fast[1][1] is not self.tracker.gate):
            got_odometry = False
            for msg in msgs:
                got_odometry |= self._handle_one(msg, read_s, read_perf_s, origin)
            return got_odometry
        handle, ctx = fast
        got_odometry = False
        i, n = 0, len(msgs)
        while True:
            r = handle(ctx, msgs, i, read_s, read_perf_s)
            if r & 1:
                got_odometry = True
            i = r >> 1
            if i >= n:
                return got_odometry
            got_odometry |= self._handle_one(msgs[i], read_s, read_perf_s, None)
            i += 1

    def _handle_one(self, msg, read_s: float, read_perf_s: float, origin=None) -> bool:
        """One received message (see `_handle`); whether it was a vehicle ODOMETRY."""
        kind = msg.get_type()
        if origin is not None and kind not in GCS_MESSAGES:
            return False
        tracker = self.tracker
        for_degraded = self._for_degraded      # None exactly when there is no degraded mode
        if kind == "ODOMETRY":
            gate = tracker.gate
            accepted = gate.accepted_count
            got_odometry = tracker.on_odometry(msg, read_s, read_perf_s)
            if (for_degraded is not None and gate.accepted_count > accepted
                    and not tracker.repeated):
                for_degraded.fix(tracker.estimate.x, read_s)
            return got_odometry
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "TRAJECTORY_REPRESENTATION_WAYPOINTS"):
            self._on_setpoint(msg, read_s)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            arm_refusal = ("no estimate" if tracker.estimate is None
                           else "estimate streams conflict" if tracker.conflicted(read_s)
                           else None)
            request = self.commands.handle(msg, arm_refusal, link=origin)
            if request is Request.ARM:
                self._arm_requested = True
            elif request is Request.DISARM:
                self._disarm_requested = True
        elif msg.get_srcSystem() != self.cfg.link.vehicle_system_id:
            pass
        elif kind == "HEARTBEAT":
            if msg.get_srcComponent() == self.cfg.link.vehicle_component_id:
                if not msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                    self._vehicle_disarmed = True
                # its own failsafe flies (not our commands): estimation pauses
                self._vehicle_failsafe = msg.system_status >= mavlink.MAV_STATE_CRITICAL
        elif for_degraded is not None:
            stream = self._telemetry_streams.get(kind)
            if stream is not None and not stream.accepts(msg, read_s):
                self.telemetry_discontinuous[kind] += 1
                return False
            for_degraded.message(msg, read_s)
        return False

    def _degraded_mode(self) -> DegradedMode | None:
        """The degraded mode, brought up to date with what was received for it and the
        commands sent (`PendingInputs`: in nominal flight nothing reads its state, so its
        inputs wait, and those that cannot change what a read would see are dropped
        unprocessed). A cycle that may regulate reads it before its command; the state it
        reads is the one applying each input as it came would give."""
        return self._for_degraded.settle()

    def _attitude_ok(self, tick_s: float, est_ok: bool) -> bool:
        """A fresh attitude for the regulator (either source) at this cycle's tick."""
        return self.degraded is not None and self._degraded_mode().attitude_ok(tick_s, est_ok)

    def _prewarm(self, x: np.ndarray) -> None:
        """Initialise the controller as arming at the estimate x would (`cycle`: flight
        time 0, the mission's reference from then, IN_FLIGHT_INIT_ITERATIONS), outside any
        armed cycle: an arming at this very estimate (a vehicle on its stand repeats it)
        then only solves, and its cycle has no initialisation in it (measured: the arming
        cycle was the fuzz run's worst, 3.45x the median). Nothing is solved between the
        pre-warm and a warm arming, so its commands are those of the initialisation in the
        arming cycle (to the run-to-run alignment noise); a pre-warm that is not used
        changes the QP's equilibration history (`flightctl.qp`), so the arming's own
        initialisation then agrees with main's only to the QP's tolerance (2.7e-9 rad/s,
        `commands_equal.py`). Arming on the ground (IDLE) flies no QP: nothing to prepare."""
        ph = self.phases
        if ph is not None and not ph.arms_airborne(x):
            return
        saved = None
        if ph is not None:      # the reference `FlightPhases.arm` installs
            saved, ph.profile = ph.profile, Mission(ph.scenario, 0.0)
        try:
            self.controller.initialize(x, 0.0, max_iter=IN_FLIGHT_INIT_ITERATIONS)
        finally:
            if ph is not None:
                ph.profile = saved
        self._prewarmed_x = np.array(x, dtype=float)

    def _prewarm_in_slack(self, tick_s: float, deadline_s: float, est_ok: bool) -> None:
        """A disarmed cycle: pre-warm at a valid estimate the controller is not prepared
        for, at most every `realtime.prewarm_every_s` and only with half a period left."""
        every_s = self.cfg.realtime.prewarm_every_s
        est = self.tracker.estimate
        if (every_s <= 0 or self.failsafe.armed or not est_ok
                or tick_s - self._prewarm_tick_s < every_s
                or (self._prewarmed_x is not None
                    and np.array_equal(est.x, self._prewarmed_x))
                or (not self.lockstep and deadline_s + 0.5 * self.period_s
                    < self.clock.now_s())):
            return
        self._prewarm_tick_s = tick_s
        self._prewarm(np.array(est.x, dtype=float))

    def _in_flight(self) -> bool:
        """Our commands fly the vehicle (armed, not handed over to the autopilot, not a
        sortie's IDLE on the ground): a disarm would stop its rotors in the air."""
        fs = self.failsafe
        return (fs.armed and fs.commanding
                and (self.phases is None or self.phases.phase.flies))

    # -- flight phases ------------------------------------------------------------------
    def _phase_request(self, request, height_m):
        """A phase command, judged and applied at this moment's flight time."""
        refusal = self._failsafe_refusal()
        if refusal is not None and request not in FAILSAFE_ALLOWS:
            return refusal
        est = self.tracker.estimate
        return self.phases.request(request, self.clock.now_s() - self._arm_tick_s,
                                   None if est is None else np.array(est.x), height_m)

    def _failsafe_refusal(self) -> Refusal | None:
        """While the failsafe flies the vehicle, what a phase command or setpoint gets."""
        mode = self.failsafe.mode
        return Refusal(f"failsafe {mode.value}") if mode.failsafe else None

    def _on_setpoint(self, msg, read_s: float) -> None:
        """A SET_POSITION_TARGET_LOCAL_NED or a TRAJECTORY_REPRESENTATION_WAYPOINTS (which
        names no target: it is ours when it comes from a command source)."""
        whole = msg.get_type() == "TRAJECTORY_REPRESENTATION_WAYPOINTS"
        ours = (self.commands.allowed(msg.get_srcSystem(), msg.get_srcComponent()) if whole
                else self.commands.setpoint_source_ok(msg))
        if self.phases is None or not ours:
            self.setpoint_counts["not ours"] += 1
            return
        t = read_s - self._arm_tick_s
        try:
            refusal = self._failsafe_refusal()
            if refusal is None:
                refusal = (self.phases.trajectory(decode_waypoints(msg), t) if whole
                           else self.phases.setpoint(decode_setpoint(msg), t))
            reason = None if refusal is None else refusal.reason
        except SetpointRejected as exc:
            reason = str(exc)
        if reason is None:
            self.setpoint_counts["accepted"] += 1
            return
        self.setpoint_counts["refused"] += 1
        last_reason, last_s = self._refused_text
        if reason != last_reason or read_s - last_s >= REFUSED_SETPOINT_TEXT_S:
            self._refused_text = (reason, read_s)
            what = "trajectory" if whole else "setpoint"
            log.warning("%s from %d/%d refused: %s", what, msg.get_srcSystem(),
                        msg.get_srcComponent(), reason)
            self.commands.status_text(mavlink.MAV_SEVERITY_WARNING,
                                      f"{what} refused: {reason}")

    def _phase_cycle(self, tick_s: float, flight_t: float, arming: bool, est_ok: bool):
        """The phases' part of a cycle: (whether the QP may run, an idle command or None,
        whether to initialise the controller first)."""
        ph, fs = self.phases, self.failsafe
        if not fs.armed:
            if ph.phase is not Phase.DISARMED:
                ph.disarmed(flight_t)
            return True, None, False
        tracker = self.tracker
        estimate = tracker.estimate
        x = estimate.x                    # read-only: what the phases keep of it stays
        if arming:
            ph.arm(x, flight_t)
        elif est_ok and fs.mode in _CONTROLLER_MODES:
            ph.advance(flight_t, x, self._last_u)
        # at rest on the ground a perfect estimate repeats itself: not a frozen estimator
        # (judged on the estimate's floats: the same numbers as x, without numpy's scalar)
        tracker.watch_freeze(not ph.near_ground(estimate.values))
        if ph.disarm_requested:           # touchdown, or a land command on the ground
            ph.disarm_requested = False
            fs.disarm(tick_s, Cause.LANDED)
            return False, None, False
        if ph.phase is _IDLE:
            if fs.mode.failsafe:          # on the ground there is nothing to level: disarm
                fs.disarm(tick_s, Cause.LANDED)
            return False, ph.idle_input, False
        init, ph.reinitialise = ph.reinitialise, False
        return True, None, init

    def _announce_phases(self) -> None:
        ph = self.phases
        new = ph.transition_count - self._phases_announced
        if new:
            for tr in list(ph.transitions)[-min(new, len(ph.transitions)):]:
                log.info("phase: %s", tr)
                self.commands.status_text(mavlink.MAV_SEVERITY_INFO, tr.text)
            self._phases_announced = ph.transition_count

    def _announce_transitions(self) -> None:
        """A STATUSTEXT for every failsafe transition since the last announcement (sent
        before the cycle's command); a hand-over also asks the autopilot to land
        (MAV_CMD_NAV_LAND), so that its failsafe does not wait for its command timeout."""
        fs = self.failsafe
        new = fs.transition_count - self._announced
        if new:
            for tr in list(fs.transitions)[-min(new, len(fs.transitions)):]:
                self.commands.announce(tr)
                log.warning("failsafe: %s", tr)
                if tr.new is Mode.HANDOVER:
                    self._hand_over()
            self._announced = fs.transition_count

    def _wait_lockstep(self) -> None:
        """Lockstep: read until the vehicle's next step arrives, then whatever else that
        step sent, or until a wall timeout.

        A step is a vehicle time stamp (ODOMETRY time_usec, ATTITUDE_QUATERNION
        time_boot_ms) newer than the last one; with neither flowing (both stopped), a
        VFR_HUD, once a wait has ended without a stamped message."""
        end = time.monotonic() + LOCKSTEP_WAIT_S
        fd = self.link.fileno()
        while self._running:
            msgs = self.link.poll(POLL_MAX_MESSAGES, NEWEST_ONLY)
            if msgs:
                self._handle(msgs, self.clock.now_s(), self.clock.perf_s())
            if self._lockstep_stepped(msgs):
                while select.select([fd], [], [], LOCKSTEP_STEP_GAP_S)[0]:
                    more = self.link.poll(POLL_MAX_MESSAGES, NEWEST_ONLY)
                    if not more:
                        break
                    self._handle(more, self.clock.now_s(), self.clock.perf_s())
                    self._lockstep_stepped(more)
                return
            remaining = end - time.monotonic()
            if remaining <= 0:
                self._lockstep_unstamped = True
                return
            select.select([fd], [], [], remaining)

    def _lockstep_stepped(self, msgs) -> bool:
        vehicle = self.cfg.link.vehicle_system_id
        stamped = unstamped = False
        for m in msgs:
            if m.get_srcSystem() != vehicle:
                continue
            kind = m.get_type()
            if kind in ("ODOMETRY", "ATTITUDE_QUATERNION"):
                t = m.time_usec * 1e-6 if kind == "ODOMETRY" else m.time_boot_ms * 1e-3
                if t > self._lockstep_step_t + 5e-4:
                    self._lockstep_step_t = t
                    stamped = True
            elif kind == "VFR_HUD":
                unstamped = True
        if stamped:
            self._lockstep_unstamped = False
            return True
        return unstamped and self._lockstep_unstamped

    # -- one cycle ------------------------------------------------------------------------
    def cycle(self, k: int, tick_s: float, deadline_s: float) -> CycleRecord:
        clock = self.clock
        start_perf = clock.perf_s()
        if not self.lockstep:
            self._handle(self.link.poll(POLL_MAX_MESSAGES, NEWEST_ONLY), tick_s, start_perf)
        if self.gcs_link is not None:
            self._handle(self.gcs_link.poll(POLL_MAX_MESSAGES), tick_s, start_perf,
                         origin=self.gcs_link)
        received_perf = clock.perf_s()
        fs, tracker = self.failsafe, self.tracker
        estimate, age_s = tracker.state(tick_s)
        est_ok = estimate is _VALID
        transitions_before = fs.transition_count
        if self._disarm_requested:
            self._disarm_requested = False
            fs.disarm(tick_s)
        if self._vehicle_disarmed:
            self._vehicle_disarmed = False
            fs.vehicle_disarmed(tick_s)
        if self._stop_requested and not fs.stopping:
            fs.stop_requested(tick_s)
        if not fs.armed:
            tracker.watch_freeze(False)
            self.gc.leave_flight()
        arming = recover = False
        climb_ref = None
        # only a cycle that may regulate needs the attitude before its command: a nominal
        # one with a valid estimate asks after the feedback, and only if it failed over
        was_regulated = fs.mode.regulated
        attitude_ok = (None if est_ok and fs.mode in _CONTROLLER_MODES
                       else self._attitude_ok(tick_s, est_ok))
        arming_warm = False
        if (self._arm_requested and not fs.armed and est_ok
                and not tracker.conflicted(tick_s)):
            self._arm_requested = False
            arming_warm = (self._prewarmed_x is not None
                           and np.array_equal(tracker.estimate.x, self._prewarmed_x))
            self._prewarmed_x = None         # from now on the flight uses the controller
            self._arm_tick_s = deadline_s
            arming = True
            fs.arm(tick_s)
            tracker.watch_freeze(True)
            self.gc.enter_flight()
            decision_run = True
        else:
            decision = fs.begin_cycle(tick_s, estimate, tracker.new, attitude_ok)
            decision_run = decision.run_controller
            recover = decision.reinitialise
            climb_ref = decision.climb_ref_m_s
        flight_t = deadline_s - self._arm_tick_s
        phases = self.phases
        phases_before = phases.transition_count if phases is not None else 0
        idle_u, phase_init = None, False
        if phases is not None:
            may_run, idle_u, phase_init = self._phase_cycle(tick_s, flight_t, arming, est_ok)
            decision_run &= may_run
        ctrl = self.controller
        u_ctrl, status, ran = None, None, False
        fb_ms = 0.0
        reset_reinit = False
        deadline = None
        budget_s = self._budget_s
        if budget_s is not None:
            # the rule of `flightctl.deadline`, its figures planned after the last cycle
            deadline = Deadline(start_perf + self._room_s, clock.perf_s)
        fb_end_cpu = None
        if decision_run:
            x = np.array(tracker.estimate.x)
            # as `flightctl sim`: initialise, then feedback; after an estimator reset the
            # state jumped, so the prepared QP is for another state
            if (arming and not arming_warm) or tracker.reinitialise or phase_init:
                reset_reinit, tracker.reinitialise = tracker.reinitialise, False
                if deadline is not None:
                    # after an initialisation the QP is new (a fresh guess: more
                    # iterations than in cruise), and its preparation was just done: the
                    # feedback may use the whole budget
                    deadline = Deadline(start_perf + budget_s, clock.perf_s)
                ctrl.initialize(x, flight_t, max_iter=IN_FLIGHT_INIT_ITERATIONS,
                                deadline=self._leaving_room_for_feedback(deadline))
            elif deadline is not None and self._whole_budget:
                deadline = Deadline(start_perf + budget_s, clock.perf_s)
            self._whole_budget = False
            # the estimate's own time: the first sample (`estimation.first_sample_feedback`)
            # is timed on the estimates' clock, as `EstimatorFeed` times the others
            u_ctrl = ctrl.feedback(x, flight_t, self._with_a_solve_s_share(deadline),
                                   measured_s=tracker.estimate.time_s)
            fb_end_cpu = time.thread_time()
            fb_ms = ctrl.times.feedback
            status = ctrl.last_status
            ran = True
            self.deadline_failures += status is _DEADLINE
            fs.after_feedback(tick_s, status.ok)
        if climb_ref is None and not fs.mode.regulated:
            u_reg = None             # what the two calls below return then (a nominal cycle)
        else:
            climb_ref = self._entered_regulation(tick_s, climb_ref, attitude_ok, est_ok)
            u_reg = self._regulate(tick_s, climb_ref, est_ok, was_regulated)
        out = fs.command(u_ctrl if idle_u is None else idle_u, u_reg)
        msg = None
        try:
            if out is not None:
                msg = self.output.encode(self.link.mav, *out, tick_s)
        except NonFiniteCommand as exc:
            log.error("command rejected (%s): failsafe", exc)
            fs.command_rejected(tick_s)
            climb_ref = self._entered_regulation(tick_s, None, attitude_ok, est_ok)
            out = fs.command(None, self._regulate(tick_s, climb_ref, est_ok, False))
            msg = None if out is None else self.output.encode(self.link.mav, *out, tick_s)
        if fs.transition_count != self._announced:
            self._announce_transitions()
        if self.phases is not None and self.phases.transition_count != self._phases_announced:
            self._announce_phases()
        u_model, armed = out if out is not None else (None, fs.armed)
        if msg is not None:
            self.link.send(msg)
            sent_perf = clock.perf_s()            # the command is on the wire
            if armed:
                fs.sent(u_model)
                self._last_u = u_model
        else:
            sent_perf = clock.perf_s()
        # -- the command is out: what follows prepares the next cycle and records this one
        if ran and status.ok and not getattr(getattr(ctrl, "rti", None), "last_solve_affine",
                                             False):
            # for the next cycle's share (`_plan_budget`): of feedbacks that ran ProxQP only
            # (`qp.affine_feedback`: the map's take ~0.05 ms; a share of twice that cut the
            # ProxQP solve of a cycle the map refused, three in a row: a hand-over)
            self._feedback.add(fb_ms * 1e-3)
        if msg is not None:
            if armed and self.degraded is not None:
                self._for_degraded.sent(tick_s, u_model, est_ok)
        else:
            self.output.last_speeds_rad_s = [0.0] * 4
        if self.parts.estimator_feed is not None:
            self.parts.estimator_feed.after_send(
                ctrl, ran, tracker.estimate, tracker.read_s, clock.now_s(),
                u_model if msg is not None else None,
                failsafe_flew=(msg is not None and armed and fs.mode.regulated)
                or self._vehicle_failsafe,
                on_ground=(phases is not None and tracker.estimate is not None
                           and phases.near_ground(tracker.estimate.values)))
        changed = (fs.transition_count != transitions_before
                   or (phases is not None and phases.transition_count != phases_before))
        mode = fs.mode                         # this cycle's (a recovery changes it)
        phase = phases.phase if phases is not None else None
        hb = self._heartbeat
        if hb[0] is not mode or hb[1] is not phase:    # worked out on a change only
            hb = self._heartbeat = (mode, phase, *heartbeat_fields(mode),
                                    phase.custom_mode if phase is not None else 0)
        hb_status, hb_mode, custom_mode = hb[2], hb[3], hb[4]
        self.link.send_heartbeat_if_due(tick_s, hb_status, hb_mode, force=changed,
                                        custom_mode=custom_mode)
        if self.gcs_link is not None:
            self.gcs_link.send_heartbeat_if_due(tick_s, hb_status, hb_mode, force=changed,
                                                custom_mode=custom_mode)
        latency_ms = ((sent_perf - tracker.read_perf_s) * 1e3 if ran and tracker.new
                      else None)
        tracker.consumed()
        if recover:
            # after the ladder command went out: the slow re-initialisation, for the next
            # cycle's flight time, onto a hold or a landing from where the vehicle is
            if self.phases is not None:
                self.phases.failsafe_recovered(flight_t + self.period_s,
                                               tracker.estimate.x,
                                               descending=fs.mode is Mode.DESCEND)
            ctrl.initialize(np.array(tracker.estimate.x), flight_t + self.period_s,
                            max_iter=IN_FLIGHT_INIT_ITERATIONS, deadline=deadline)
            tracker.reinitialise = False
            fs.recovered(tick_s)
            self._announce_transitions()
            self._whole_budget = True
        if ran:
            ctrl.prepare()
        end_perf = clock.perf_s()
        # -- the records (bookkeeping, not the cycle's work)
        work_ms = (end_perf - start_perf) * 1e3
        rec = CycleRecord(k=k, tick_s=tick_s, deadline_s=deadline_s,
                          flight_t_s=flight_t if ran else None, mode=mode.value,
                          estimate=estimate.value,
                          estimate_age_ms=None if age_s is None else age_s * 1e3,
                          latency_ms=latency_ms,
                          work_ms=work_ms, receive_ms=(received_perf - start_perf) * 1e3,
                          feedback_ms=fb_ms, armed=bool(armed),
                          reinitialised=(arming and not arming_warm) or recover
                          or reset_reinit or phase_init,
                          command_rad_s=list(self.output.last_speeds_rad_s))
        if self.phases is not None:
            rec.phase = self.phases.phase.value
        if ran:
            t = ctrl.times
            p = ctrl.prediction
            rec.preparation_ms, rec.gains_ms, rec.tubes_ms = t.preparation, t.gains, t.tubes
            rec.qp_status = status.value
            rec.qp_relaxed = ctrl.rti.last_solve_relaxed
            rec.qp_iterations = int(p.qp_iterations)
            rec.rho_u_max = float(np.max(p.rho_u))
            if p.slack is not None:
                rec.slack = dict(zip(p.row_labels, p.slack.tolist(), strict=True))
            rec.position = [float(v) for v in tracker.estimate.x[0:3]]
            if ctrl.estimator is not None:
                rec.p_hat, rec.p_std = ctrl.estimator.p_hat.tolist(), ctrl.estimator.std.tolist()
                rec.estimation_ms = t.estimation
        rec.overrun = (not self.lockstep) and self.stats.is_overrun(tick_s, deadline_s,
                                                                     rec.work_ms)
        self.stats.add(rec)
        x_now = tracker.estimate.x if tracker.estimate is not None else None
        for sink in self.sinks:     # enqueue only: a slow sink has its own thread
            sink.cycle(rec, x_now, u_model, ctrl)
        if fb_end_cpu is not None and not recover:
            # the feedback's reserve covers what follows it up to here, the records too
            self._after_feedback.add(time.thread_time() - fb_end_cpu)
        if budget_s is not None:
            self._plan_budget()
        self._watchdog(rec.overrun)
        self._prewarm_in_slack(tick_s, deadline_s, est_ok)
        return rec

    def _plan_budget(self) -> None:
        """After a cycle, the next feedback's figures (so that none is worked out between
        its estimate and its command): its room, the cycle budget less RESERVE_QUANTILE of
        the recent work after the feedback (at most half the budget), and its share."""
        b = self.budget_s
        reserve_s = min(self._after_feedback.quantile_s(RESERVE_QUANTILE, b / 4), b / 2)
        self._room_s = b - reserve_s
        self._share_s = (SOLVE_SHARE * self._feedback.median_s() if self._feedback.known
                         else b / 2)              # the first feedback in flight

    def _with_a_solve_s_share(self, deadline: Deadline | None) -> Deadline | None:
        """The feedback's deadline: the cycle's, but never less than SOLVE_SHARE x the
        median time of a successful feedback of this thread's CPU time from now
        (`ShareDeadline`). A cycle that started late (the process was preempted, or the
        receive or an initialisation took the time) still gets its normal solve: the
        budget cuts a runaway solve, it does not fail a cheap one for time lost before it
        (measured at load 12: every cycle after arming failed with no room, 13 in a row,
        then stale estimates and a hand-over), nor for a preemption inside its share."""
        if deadline is None:
            return None
        return ShareDeadline(deadline.at_s, deadline.clock, self._share_s, self.clock.cpu_s)

    def _leaving_room_for_feedback(self, deadline: Deadline | None) -> Deadline | None:
        """The deadline of an initialisation in a cycle: the cycle's feedback still fits."""
        if deadline is None:
            return None
        return Deadline(deadline.at_s - RESERVE_FACTOR * self._feedback.median_s(),
                        deadline.clock)

    def _entered_regulation(self, tick_s: float, climb_ref, attitude_ok: bool | None,
                            est_ok: bool):
        """LEVEL entered after the decision (the QP failed N times, a non-finite command):
        the regulator flies this very cycle, or, without a fresh attitude, hand over.
        `attitude_ok` None: not asked yet (a nominal cycle)."""
        fs = self.failsafe
        if not fs.mode.regulated or climb_ref is not None:
            return climb_ref
        if attitude_ok is None:
            attitude_ok = self._attitude_ok(tick_s, est_ok)
        if attitude_ok:
            return 0.0
        fs.hand_over(tick_s)
        return None

    def _regulate(self, tick_s: float, climb_ref, est_ok: bool, was_regulated: bool):
        """The level-and-descend command of this cycle (None when it does not fly)."""
        if climb_ref is None or self.degraded is None:
            return None
        deg = self._degraded_mode()
        if not was_regulated:
            deg.take_over(tick_s, est_ok)
        return deg.command(tick_s, climb_ref, est_ok)

    def _hand_over(self) -> None:
        lc = self.cfg.link
        self.link.send(self.link.mav.command_long_encode(
            lc.vehicle_system_id, lc.vehicle_component_id, mavlink.MAV_CMD_NAV_LAND, 0,
            0, 0, 0, 0, 0, 0, 0))

    def _watchdog(self, overrun: bool) -> None:
        if not self.notifier.enabled:
            return
        self._watchdog_clean &= not overrun
        now = time.monotonic()
        if now - self._watchdog_last >= self.cfg.realtime.watchdog_ping_s:
            if self._watchdog_clean:
                self.notifier.watchdog()
            self._watchdog_last = now
            self._watchdog_clean = True

    # -- the loop -------------------------------------------------------------------------
    def run(self) -> int:
        self.start()
        k = 0                      # cycles run
        slot = 1                   # deadline index: deadline = t0 + slot * period
        period = self.period_s
        clock = self.clock
        prefetch = getattr(self.link, "prefetch", None)   # a fake link in tests has none
        t0 = clock.now_s()
        try:
            while self._running:
                if self.lockstep:
                    clock.set(k * period)
                    self._wait_lockstep()
                    tick = deadline = clock.now_s()
                else:
                    deadline = t0 + slot * period
                    delay = deadline - clock.now_s()
                    if delay > PREFETCH_BEFORE_S and prefetch is not None:
                        time.sleep(delay - PREFETCH_BEFORE_S)
                        early = prefetch(POLL_MAX_MESSAGES, NEWEST_ONLY)
                        if early:
                            self.tracker.precheck(early)
                        delay = deadline - clock.now_s()
                    if delay > 0:
                        time.sleep(delay)
                    tick = clock.now_s()
                    behind = int((tick - deadline) // period)
                    if behind > 0:               # skip whole missed periods, do not catch up
                        slot += behind
                        self.skipped_periods += behind
                        deadline = t0 + slot * period
                if not self._running:
                    break
                self.cycle(k, tick, deadline)
                k += 1
                slot += 1
                if not self.lockstep:
                    self.gc.collect_in_slack(t0 + slot * period - clock.now_s(), period)
                if self._print_stats:
                    self._print_stats = False
                    self._report()
                fs = self.failsafe
                if fs.stopping and not (fs.armed and fs.commanding):
                    break                        # stop requested: landed or handed over
                if (self.duration_s is not None and fs.transition_count
                        and not fs.mode.regulated
                        and deadline - self._arm_tick_s >= self.duration_s - 1e-9):
                    break                        # flown for duration_s (a descent ends first)
        finally:
            self.shutdown()
        return 0

    def extra_summary(self) -> dict:
        gate = self.tracker.gate
        return {
            "odometry accepted": gate.accepted_count,
            "odometry new time bases": gate.new_time_bases,
            "odometry prechecked": gate.prechecks_used,
            "odometry rejected": {r.value: n for r, n in gate.reject_counts.items() if n},
            "odometry streams interleaved": gate.interleaved_resets,
            "link dropped": {r.value: n for r, n in self.link.drop_counts.items() if n},
            "odometry superseded": self.link.superseded(mavlink.MAVLINK_MSG_ID_ODOMETRY),
            "attitude superseded": self.link.superseded(
                mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION),
            "telemetry discontinuous": {k: n for k, n in self.telemetry_discontinuous.items()
                                        if n},
            # decoded and refused by the degraded mode (not finite, |q|, limits); inputs it
            # never had to apply (`PendingInputs`)
            "telemetry rejected": (self._for_degraded.settle().rejected
                                   if self._for_degraded is not None else 0),
            "telemetry superseded": (self._for_degraded.superseded
                                     if self._for_degraded is not None else 0),
            "failsafe transitions": self.failsafe.transition_count,
            "commands": {k: n for k, n in self.commands.counts.items() if n},
            "setpoints": {k: n for k, n in self.setpoint_counts.items() if n},
            "phase transitions": (self.phases.transition_count
                                  if self.phases is not None else 0),
            "skipped periods": self.skipped_periods,
            "controller solver failures": self.controller.diagnostics.solver_failures,
            "controller relaxed solves": self.controller.diagnostics.relaxed_solves,
            "qp over budget": self.deadline_failures,
            "cycle budget ms": None if self.budget_s is None else self.budget_s * 1e3,
            "peer alive": self.link.peer_alive(self.clock.now_s(),
                                               self.cfg.link.peer_timeout_s),
            "realtime": self.rt_status,
            # the compiled command path (`flightctl.service.command_frame`): commands it
            # built, commands the Python path built
            "commands compiled": getattr(self.output, "compiled_count", None),
            "commands python": getattr(self.output, "python_count", None),
            **self._estimation_summary(),
        }

    def _estimation_summary(self) -> dict:
        est, feed = self.controller.estimator, self.parts.estimator_feed
        if est is None or feed is None:
            return {}
        return {"estimation": {"p_hat": [round(v, 5) for v in est.p_hat.tolist()],
                               "p_std": [float(f"{v:.3g}") for v in est.std.tolist()],
                               "payload changes detected": est.jumps,
                               "outliers ignored": est.outliers,
                               "paused cycles (failsafe)": feed.paused_cycles,
                               "paused cycles (on the ground)": feed.ground_cycles,
                               "unpaired estimates": self.controller.timeline.skipped}}

    def _report(self) -> None:
        summary = self.stats.summary()
        extra = self.extra_summary()
        print(format_summary(summary, extra), file=sys.stderr, flush=True)
        for sink in self.sinks:
            sink.summary({"summary": summary, "extra": extra})

    def shutdown(self) -> None:
        self.notifier.stopping()
        fs = self.failsafe
        if fs.armed and fs.commanding:
            log.warning("stopping while armed (%s): handing over to the vehicle "
                        "(MAV_CMD_NAV_LAND); its command-loss failsafe lands it",
                        fs.mode.value)
            self.commands.status_text(mavlink.MAV_SEVERITY_EMERGENCY,
                                      announcement(Mode.HANDOVER, "service stopping"))
            self._hand_over()
        self.gc.release()
        print("flightctl serve: stopped", flush=True)
        self._report()
        for tr in self.failsafe.transitions:
            log.info("failsafe at %.3f: %s", tr.at_s, tr)
        for sink in self.sinks:
            sink.close()
        self.sinks = []
        self.link.close()
        if self.gcs_link is not None:
            self.gcs_link.close()
        self.notifier.close()


def build_service(cfg: ServiceConfig, *, arm: bool = False, lockstep: bool = False,
                  duration_s: float | None = None, scenario: Scenario | None = None,
                  sinks=()) -> Service:
    """The one factory: every part of the service from its configuration.

    `sinks` are extra per-cycle sinks built by the caller (e.g. a rerun logger wrapped in
    `flightctl.service.sinks.RerunSink`); the cycle log (`log_path`) is added here.
    """
    scenario = scenario if scenario is not None else load_scenario(cfg.scenario)
    limits = plausibility_from(cfg.estimate, scenario.vehicle)   # a bad limit: before all
    overrides = {"horizon": cfg.horizon} if cfg.horizon else {}
    if cfg.estimation:
        overrides["estimation.enabled"] = True
    if cfg.realtime.affine_feedback:
        overrides["qp.affine_feedback"] = True
    controller = make_controller(cfg.controller, scenario, period_s=cfg.period_s, **overrides)
    feed = None
    if controller.estimator is not None:     # told the estimate source's noise
        cc = controller.scenario.controller
        controller.use_estimator(make_estimator(scenario.vehicle, controller.period_s,
                                                cc.param_deviation_max, cc.estimation,
                                                cfg.estimate.noise_std,
                                                cfg.estimate.command_timing_std_s,
                                                cfg.estimate.outlier_probability,
                                                exact_samples=False))
        feed = EstimatorFeed(cfg.estimate.latency_s)
        controller.samples_timed_by_loop = True   # `observed` times the samples
    clock = VirtualClock() if lockstep else MonotonicClock()
    lc = cfg.link
    signing = None
    if cfg.signing.enabled:
        sc = cfg.signing
        signing = SigningConfig(Path(sc.key_path), Path(sc.timestamp_path), sc.link_id,
                                future_tolerance_s=sc.future_tolerance_s,
                                new_stream_window_s=sc.new_stream_window_s)
    try:
        link = MavlinkLink(lc.device, system_id=lc.system_id, component_id=lc.component_id,
                           peer_system_id=lc.vehicle_system_id,
                           heartbeat_period_s=lc.heartbeat_period_s, signing=signing,
                           tlog_path=lc.tlog_path or None,
                           max_datagram_bytes=lc.max_datagram_bytes, clock=clock.now_s)
    except KeyFileError as exc:
        raise ConfigError(f"signing.key_path: {exc}") from None
    except TimestampFileError as exc:
        raise ConfigError(f"signing.timestamp_path: {exc}") from None
    except OSError as exc:      # a taken port (PortInUse), an address we cannot bind, ...
        raise ConfigError(f"link.device {lc.device}: {exc.strerror or exc}") from None
    link.send_all = command_frame.send_all()      # None without a compiler
    link.recv_into = command_frame.recv_into()
    gcs_link = None
    if lc.gcs_device:
        try:
            gcs_link = MavlinkLink(lc.gcs_device, system_id=lc.system_id,
                                   component_id=lc.component_id,
                                   heartbeat_period_s=lc.heartbeat_period_s, signing=None,
                                   max_datagram_bytes=lc.max_datagram_bytes,
                                   clock=clock.now_s)
        except OSError as exc:
            link.close()
            raise ConfigError(f"link.gcs_device {lc.gcs_device}: "
                              f"{exc.strerror or exc}") from None
    vehicle = scenario.vehicle
    fc = cfg.failsafe
    gate = OdometryFilter(lc.vehicle_system_id, lc.quaternion_tolerance, limits)
    tracker = EstimateTracker(gate, fc.stale_after_s, clock.now_s, fc.freeze_repeats)
    degraded = DegradedMode(vehicle, cfg.period_s, fc.attitude_fresh_s, fc.height_fresh_s,
                            fc.velocity_young_s, lc.quaternion_tolerance, limits,
                            Clearance.of_scenario(scenario, fc.obstacle_margin_m))
    failsafe = Failsafe(cfg.failsafe, controller.N, vehicle.hover_input)
    output = CommandOutput(RotorUnits.of(vehicle),
                           ActuatorOutput(tuple(lc.rotor_order), lc.actuator_message,
                                          lc.vehicle_system_id, lc.vehicle_component_id))
    log_header = provenance({"service": cfg, "scenario": controller.scenario})
    log_sink = (CycleLogSink(cfg.log_path, log_header, cfg.log_prediction,
                             cfg.log_max_bytes, cfg.log_backups) if cfg.log_path else None)
    all_sinks = ([log_sink] if log_sink else []) + list(sinks)
    parts = ServiceParts(controller=controller, link=link, tracker=tracker,
                         failsafe=failsafe, output=output, clock=clock,
                         commands=CommandHandler(link, lc.system_id, lc.component_id,
                                                 lc.command_sources),
                         sinks=all_sinks,
                         notifier=Notifier(), gc=rt.GcPolicy(cfg.realtime.gc_freeze),
                         initial_state=hover_state(scenario.start),
                         scenario_name=scenario.name, degraded=degraded,
                         phases=FlightPhases(cfg.phases, scenario, vehicle.hover_input),
                         gcs_link=gcs_link,
                         estimator_feed=feed)
    return Service(cfg, parts, arm=arm, lockstep=lockstep, duration_s=duration_s)


def serve(cfg: ServiceConfig, *, arm: bool = False, lockstep: bool = False,
          duration_s: float | None = None, scenario: Scenario | None = None,
          sinks=()) -> int:
    service = build_service(cfg, arm=arm, lockstep=lockstep, duration_s=duration_s,
                            scenario=scenario, sinks=sinks)
    service.install_signal_handlers()
    rc = service.run()
    return INTERRUPTED_EXIT if service.interrupted else rc


__all__ = ["Mode", "Service", "ServiceParts", "build_service", "serve"]
