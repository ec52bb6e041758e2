"""`flightctl serve`: the controller in a fixed-rate loop over MAVLink.

`Service` is a thin loop over parts handed to it (`ServiceParts`: controller, link,
estimate tracker, failsafe, command output, clock, sinks); `build_service` is the one
factory that builds them from the configuration. One cycle, at absolute deadlines
t_k = t_0 + k * period (no drift; missed deadlines are skipped, not caught up):

1. poll the link (non-blocking), pass ODOMETRY through the estimate tracker (only accepted
   estimates reach the controller), handle COMPONENT_ARM_DISARM;
2. failsafe decision for the estimate (see `flightctl.service.failsafe`);
3. feedback phase (QP) on the newest estimate, if the mode runs the controller;
4. command out (`flightctl.service.output`: checked and clipped once, never non-finite);
5. heartbeat from the loop itself (a hung loop stops it);
6. preparation phase for the next deadline;
7. per-cycle record to the sinks, systemd watchdog, garbage collection in the slack.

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
from flightctl.config import ConfigError
from flightctl.controllers import Controller
from flightctl.model import hover_state
from flightctl.provenance import provenance
from flightctl.rotors import NonFiniteCommand, RotorUnits
from flightctl.scenario import Scenario
from flightctl.service import rt
from flightctl.service.clock import MonotonicClock, VirtualClock
from flightctl.service.commands import CommandHandler, Request, heartbeat_fields
from flightctl.service.config import ServiceConfig
from flightctl.service.estimate import EstimateState, EstimateTracker, plausibility_from
from flightctl.service.failsafe import Failsafe, Mode
from flightctl.service.notify import Notifier
from flightctl.service.output import CommandOutput
from flightctl.service.sinks import CycleLogSink
from flightctl.service.stats import CycleRecord, LoopStats, format_summary
from hw_interface.actuators import ActuatorOutput
from hw_interface.link import MavlinkLink
from hw_interface.odometry import OdometryFilter
from hw_interface.signing import KeyFileError, SigningConfig, TimestampFileError

log = logging.getLogger("flightctl.serve")

IN_FLIGHT_INIT_ITERATIONS = 5
"""Gauss-Newton iterations of a (re-)initialisation inside a cycle (~1.5 ms each)."""

LOCKSTEP_WAIT_S = 1.0
"""Lockstep: wall time to wait for the next estimate before the cycle runs without one."""

POLL_MAX_MESSAGES = 256
"""Messages read per poll: a flood cannot stall the loop; the rest waits a cycle."""


@dataclass
class ServiceParts:
    """What the loop works with; `build_service` makes them from the configuration, unit
    tests hand in fakes (a link with `poll`/`send`/`send_heartbeat_if_due`/`mav`, a clock
    with `now_s`/`perf_s`)."""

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
        self.period_s = cfg.period_s
        self.lockstep = lockstep
        self.duration_s = duration_s
        self.stats = LoopStats(self.period_s, cfg.realtime.overrun_fraction)
        self._rt_apply = rt_apply
        self._arm_requested = arm
        self._disarm_requested = False
        self._running = True
        self._print_stats = False
        self._arm_tick_s = 0.0
        self._watchdog_last = -math.inf
        self._watchdog_clean = True
        self.rt_status: dict = {}
        self.skipped_periods = 0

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
        self.notifier.ready(f"ready, {self.controller.kind} at {self.cfg.rate_hz:g} Hz")
        print(f"flightctl serve: READY {self.controller.kind} N={self.controller.N} "
              f"{self.cfg.rate_hz:g} Hz {self.parts.scenario_name} on {self.cfg.link.device}"
              f"{' (lockstep)' if self.lockstep else ''}", flush=True)

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGTERM, lambda *_: self.stop())
        signal.signal(signal.SIGINT, lambda *_: self.stop())
        signal.signal(signal.SIGUSR1, lambda *_: setattr(self, "_print_stats", True))

    def stop(self) -> None:
        self._running = False

    # -- receiving ----------------------------------------------------------------------
    def _handle(self, msgs, read_s: float, read_perf_s: float) -> bool:
        """Process received messages; return whether any vehicle ODOMETRY was among them."""
        got_odometry = False
        for msg in msgs:
            kind = msg.get_type()
            if kind == "ODOMETRY":
                got_odometry |= self.tracker.on_odometry(msg, read_s, read_perf_s)
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                request = self.commands.handle(msg, self.tracker.estimate is not None)
                if request is Request.ARM:
                    self._arm_requested = True
                elif request is Request.DISARM:
                    self._disarm_requested = True
        return got_odometry

    def _announce_transitions(self) -> None:
        """A STATUSTEXT for every failsafe transition since the last cycle."""
        fs = self.failsafe
        new = fs.transition_count - self._announced
        if new:
            for tr in list(fs.transitions)[-min(new, len(fs.transitions)):]:
                self.commands.announce(tr)
            self._announced = fs.transition_count

    def _wait_lockstep(self) -> None:
        """Lockstep: read until the vehicle's next ODOMETRY arrives (or a wall timeout)."""
        end = time.monotonic() + LOCKSTEP_WAIT_S
        fd = self.link.fileno()
        while self._running:
            msgs = self.link.poll(POLL_MAX_MESSAGES)
            if msgs and self._handle(msgs, self.clock.now_s(), self.clock.perf_s()):
                return
            remaining = end - time.monotonic()
            if remaining <= 0:
                return
            select.select([fd], [], [], remaining)

    # -- one cycle ------------------------------------------------------------------------
    def cycle(self, k: int, tick_s: float, deadline_s: float) -> CycleRecord:
        clock = self.clock
        start_perf = clock.perf_s()
        if not self.lockstep:
            self._handle(self.link.poll(POLL_MAX_MESSAGES), tick_s, start_perf)
        fs, tracker = self.failsafe, self.tracker
        estimate, age_s = tracker.state(tick_s)
        est_ok = estimate is EstimateState.VALID
        if self._disarm_requested:
            self._disarm_requested = False
            fs.disarm(tick_s)
            self.gc.leave_flight()
        arming = recover = False
        if self._arm_requested and not fs.armed and est_ok:
            self._arm_requested = False
            self._arm_tick_s = deadline_s
            arming = True
            fs.arm(tick_s)
            self.gc.enter_flight()
            decision_run = True
        else:
            decision = fs.begin_cycle(tick_s, estimate, tracker.new)
            decision_run = decision.run_controller
            recover = decision.reinitialise
        flight_t = deadline_s - self._arm_tick_s
        ctrl = self.controller
        u_ctrl, status, ran = None, None, False
        fb_ms = 0.0
        reset_reinit = False
        if decision_run:
            x = np.array(tracker.estimate.x)
            # as `flightctl sim`: initialise, then feedback; after an estimator reset the
            # state jumped, so the prepared QP is for another state
            if arming or tracker.reinitialise:
                reset_reinit, tracker.reinitialise = tracker.reinitialise, False
                ctrl.initialize(x, flight_t, max_iter=IN_FLIGHT_INIT_ITERATIONS)
            u_ctrl = ctrl.feedback(x, flight_t)
            fb_ms = ctrl.times.feedback
            status = ctrl.last_status
            ran = True
            fs.after_feedback(tick_s, status.ok)
        u_model, armed = fs.command(u_ctrl)
        try:
            msg = self.output.encode(self.link.mav, u_model, armed, tick_s)
        except NonFiniteCommand as exc:
            log.error("command rejected (%s): failsafe", exc)
            fs.command_rejected(tick_s)
            u_model, armed = fs.command(None)
            msg = self.output.encode(self.link.mav, u_model, armed, tick_s)
        if armed:
            fs.sent(u_model)
        self.link.send(msg)
        sent_perf = clock.perf_s()
        self._announce_transitions()
        self.link.send_heartbeat_if_due(tick_s, *heartbeat_fields(fs.mode))
        rec = CycleRecord(k=k, tick_s=tick_s, deadline_s=deadline_s,
                          flight_t_s=flight_t if ran else None, mode=fs.mode.value,
                          estimate=estimate.value,
                          estimate_age_ms=None if age_s is None else age_s * 1e3,
                          latency_ms=((sent_perf - tracker.read_perf_s) * 1e3
                                      if ran and tracker.new else None),
                          work_ms=0.0, feedback_ms=fb_ms, armed=armed,
                          reinitialised=arming or recover or reset_reinit,
                          command_rad_s=self.output.last_speeds_rad_s.tolist())
        tracker.consumed()
        if recover:
            # after the ladder command went out: the slow re-initialisation, for the next
            # cycle's flight time
            ctrl.initialize(np.array(tracker.estimate.x), flight_t + self.period_s,
                            max_iter=IN_FLIGHT_INIT_ITERATIONS)
            tracker.reinitialise = False
            fs.recovered(tick_s)
            self._announce_transitions()
        if ran:
            ctrl.prepare()
            t = ctrl.times
            p = ctrl.prediction
            rec.preparation_ms, rec.gains_ms, rec.tubes_ms = t.preparation, t.gains, t.tubes
            rec.qp_status = status.value
            rec.qp_relaxed = ctrl.rti.last_solve_relaxed
            rec.qp_iterations = int(p.qp_iterations)
            rec.rho_u_max = float(np.max(p.rho_u))
            rec.position = [float(v) for v in tracker.estimate.x[0:3]]
        rec.work_ms = (clock.perf_s() - start_perf) * 1e3
        rec.overrun = (not self.lockstep) and self.stats.is_overrun(tick_s, deadline_s,
                                                                     rec.work_ms)
        self.stats.add(rec)
        x_now = tracker.estimate.x if tracker.estimate is not None else None
        for sink in self.sinks:     # enqueue only: a slow sink has its own thread
            sink.cycle(rec, x_now, u_model, ctrl)
        self._watchdog(rec.overrun)
        return rec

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
                if (self.duration_s is not None and self.failsafe.transition_count
                        and deadline - self._arm_tick_s >= self.duration_s - 1e-9):
                    break                        # flown for duration_s since arming
        finally:
            self.shutdown()
        return 0

    def extra_summary(self) -> dict:
        gate = self.tracker.gate
        return {
            "odometry accepted": gate.accepted_count,
            "odometry new time bases": gate.new_time_bases,
            "odometry rejected": {r.value: n for r, n in gate.reject_counts.items() if n},
            "link dropped": {r.value: n for r, n in self.link.drop_counts.items() if n},
            "failsafe transitions": self.failsafe.transition_count,
            "commands": {k: n for k, n in self.commands.counts.items() if n},
            "skipped periods": self.skipped_periods,
            "controller solver failures": self.controller.diagnostics.solver_failures,
            "controller relaxed solves": self.controller.diagnostics.relaxed_solves,
            "peer alive": self.link.peer_alive(self.clock.now_s(),
                                               self.cfg.link.peer_timeout_s),
            "realtime": self.rt_status,
        }

    def _report(self) -> None:
        summary = self.stats.summary()
        extra = self.extra_summary()
        print(format_summary(summary, extra), file=sys.stderr, flush=True)
        for sink in self.sinks:
            sink.summary({"summary": summary, "extra": extra})

    def shutdown(self) -> None:
        self.notifier.stopping()
        if self.failsafe.armed:
            log.warning("stopping while armed (%s): no further commands; the vehicle "
                        "side's command-loss failsafe takes over", self.failsafe.mode.value)
        self.gc.leave_flight()
        print("flightctl serve: stopped", flush=True)
        self._report()
        for tr in self.failsafe.transitions:
            log.info("failsafe at %.3f: %s", tr.at_s, tr)
        for sink in self.sinks:
            sink.close()
        self.sinks = []
        self.link.close()
        self.notifier.close()


def build_service(cfg: ServiceConfig, *, arm: bool = False, lockstep: bool = False,
                  duration_s: float | None = None, scenario: Scenario | None = None,
                  sinks=()) -> Service:
    """The one factory: every part of the service from its configuration.

    `sinks` are extra per-cycle sinks built by the caller (e.g. a rerun logger wrapped in
    `flightctl.service.sinks.RerunSink`); the cycle log (`log_path`) is added here.
    """
    scenario = scenario if scenario is not None else load_scenario(cfg.scenario)
    overrides = {"horizon": cfg.horizon} if cfg.horizon else {}
    controller = make_controller(cfg.controller, scenario, period_s=cfg.period_s, **overrides)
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
    vehicle = scenario.vehicle
    gate = OdometryFilter(lc.vehicle_system_id, lc.quaternion_tolerance,
                          plausibility_from(cfg.estimate))
    tracker = EstimateTracker(gate, cfg.failsafe.stale_after_s, clock.now_s)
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
                         scenario_name=scenario.name)
    return Service(cfg, parts, arm=arm, lockstep=lockstep, duration_s=duration_s)


def serve(cfg: ServiceConfig, *, arm: bool = False, lockstep: bool = False,
          duration_s: float | None = None, scenario: Scenario | None = None,
          sinks=()) -> int:
    service = build_service(cfg, arm=arm, lockstep=lockstep, duration_s=duration_s,
                            scenario=scenario, sinks=sinks)
    service.install_signal_handlers()
    return service.run()


__all__ = ["Mode", "Service", "ServiceParts", "build_service", "serve"]
