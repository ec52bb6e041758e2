"""`flightctl serve`: the controller in a fixed-rate loop over MAVLink.

One cycle, at absolute deadlines t_k = t_0 + k * period (no drift; missed deadlines are
skipped, not caught up):

1. poll the link (non-blocking), pass ODOMETRY through `OdometryFilter` (only accepted
   estimates reach the controller), handle COMPONENT_ARM_DISARM;
2. failsafe decision for the estimate (see `flightctl.service.failsafe`);
3. feedback phase (QP) on the newest estimate, if the mode runs the controller;
4. command out (rotor speeds clipped to the vehicle range; never non-finite);
5. heartbeat from the loop itself (a hung loop stops it);
6. preparation phase for the next deadline;
7. per-cycle record, systemd watchdog, garbage collection in the remaining slack.

In lockstep mode (tests) the loop does not follow the wall clock: a cycle starts when the
next estimate arrives and its time is virtual, k * period.
"""

from __future__ import annotations

import json
import logging
import math
import select
import signal
import sys
import time
from pathlib import Path

import numpy as np

from flightctl import load_scenario, make_controller
from flightctl.model import hover_state
from flightctl.provenance import provenance
from flightctl.service import rt
from flightctl.service.config import ServiceConfig
from flightctl.service.failsafe import Failsafe, Mode
from flightctl.service.notify import Notifier
from flightctl.service.stats import CycleRecord, LoopStats, format_summary
from hw_interface._mavlink import mavlink
from hw_interface.actuators import ActuatorOutput, CommandRejected
from hw_interface.link import MavlinkLink
from hw_interface.odometry import OdometryFilter, Rejected, StateEstimate
from hw_interface.reject import RejectReason
from hw_interface.signing import SigningConfig

log = logging.getLogger("flightctl.serve")

IN_FLIGHT_INIT_ITERATIONS = 5
"""Gauss-Newton iterations of a (re-)initialisation inside a cycle (~1.5 ms each)."""

LOCKSTEP_WAIT_S = 1.0
"""Lockstep: wall time to wait for the next estimate before the cycle runs without one."""


class Service:
    """The onboard loop. `run()` returns the process exit code."""

    def __init__(self, cfg: ServiceConfig, *, arm: bool = False, lockstep: bool = False,
                 duration_s: float | None = None, rerun_args=None):
        self.cfg = cfg
        self.period_s = cfg.period_s
        self.lockstep = lockstep
        self.duration_s = duration_s
        self._arm_requested = arm
        self._disarm_requested = False
        self._running = True
        self._print_stats = False
        self._vnow = 0.0
        self.clock = (lambda: self._vnow) if lockstep else time.monotonic

        overrides = {"horizon": cfg.horizon} if cfg.horizon else {}
        self.scenario = load_scenario(cfg.scenario)
        self.viz = None
        if rerun_args is not None:
            from flightctl.viz.cli import make_logger
            self.viz = make_logger(rerun_args, self.scenario, name="flightctl-serve",
                                   settings={"service": cfg})
        self.controller = make_controller(cfg.controller, self.scenario,
                                          period_s=self.period_s, **overrides)
        v = self.scenario.vehicle
        self.vehicle = v
        self.w_min, self.w_max = v.rotor_speed_min_rad_s, v.rotor_speed_max_rad_s
        lc = cfg.link
        self.output = ActuatorOutput(self.w_min, self.w_max, tuple(lc.rotor_order),
                                     lc.actuator_message, lc.vehicle_system_id,
                                     lc.vehicle_component_id)
        signing = None
        if cfg.signing.enabled:
            signing = SigningConfig(Path(cfg.signing.key_path),
                                    Path(cfg.signing.timestamp_path), cfg.signing.link_id)
        self.link = MavlinkLink(lc.device, system_id=lc.system_id,
                                component_id=lc.component_id,
                                peer_system_id=lc.vehicle_system_id,
                                heartbeat_period_s=lc.heartbeat_period_s, signing=signing,
                                tlog_path=lc.tlog_path or None,
                                max_datagram_bytes=lc.max_datagram_bytes, clock=self.clock)
        self.gate = OdometryFilter(lc.vehicle_system_id, lc.quaternion_tolerance)
        self.failsafe = Failsafe(cfg.failsafe, self.controller.N, v.hover_input,
                                 v.input_min, v.input_max)
        self.stats = LoopStats(self.period_s, cfg.realtime.overrun_fraction)
        self.gc = rt.GcPolicy(cfg.realtime.gc_freeze)
        self.notifier = Notifier()
        self._log_fh = open(cfg.log_path, "w") if cfg.log_path else None
        if self._log_fh is not None:  # first line: what wrote this log (replay skips it)
            self._log_fh.write(json.dumps({"provenance": provenance(
                {"service": cfg, "scenario": self.controller.scenario})}, default=str) + "\n")
        self._estimate: StateEstimate | None = None
        self._estimate_read_s = -math.inf     # loop clock
        self._estimate_read_perf = 0.0
        self._estimate_new = False
        self._last_vehicle_odometry_ok = True
        self._last_reject: str = ""
        self._reject_logged_s: dict[RejectReason, float] = {}
        self._arm_tick_s = 0.0
        self._watchdog_last = -math.inf
        self._watchdog_clean = True
        self.rt_status: dict = {}
        self._last_speeds = np.zeros(4)
        self.skipped_periods = 0

    # -- setup --------------------------------------------------------------------------
    def start(self) -> None:
        """Real-time measures, then the slow initialisation (the first prepared QP)."""
        self.rt_status = rt.apply(self.cfg.realtime)
        t0 = time.perf_counter()
        self.controller.initialize(hover_state(self.scenario.start), 0.0)
        log.info("controller %s N=%d initialised in %.1f ms; %s at %.0f Hz on %s",
                 self.controller.kind, self.controller.N, (time.perf_counter() - t0) * 1e3,
                 self.scenario.name, self.cfg.rate_hz, self.cfg.link.device)
        self.notifier.ready(f"ready, {self.controller.kind} at {self.cfg.rate_hz:g} Hz")
        print(f"flightctl serve: READY {self.controller.kind} N={self.controller.N} "
              f"{self.cfg.rate_hz:g} Hz {self.scenario.name} on {self.cfg.link.device}"
              f"{' (lockstep)' if self.lockstep else ''}", flush=True)

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGTERM, lambda *_: self.stop())
        signal.signal(signal.SIGINT, lambda *_: self.stop())
        signal.signal(signal.SIGUSR1, lambda *_: setattr(self, "_print_stats", True))

    def stop(self) -> None:
        self._running = False

    # -- receiving ----------------------------------------------------------------------
    def _handle(self, msgs, read_clock_s: float, read_perf: float) -> bool:
        """Process received messages; return whether any vehicle ODOMETRY was among them."""
        got_odometry = False
        for msg in msgs:
            kind = msg.get_type()
            if kind == "ODOMETRY":
                result = self.gate.process(msg)
                if isinstance(result, StateEstimate):
                    self._estimate = result
                    self._estimate_read_s = read_clock_s
                    self._estimate_read_perf = read_perf
                    self._estimate_new = True
                    self._last_vehicle_odometry_ok = True
                    got_odometry = True
                elif isinstance(result, Rejected):
                    self._note_reject(result)
                    if result.reason is not RejectReason.WRONG_SYSTEM:
                        self._last_vehicle_odometry_ok = False
                        self._last_reject = result.reason.value
                        got_odometry = True
            elif kind == "COMMAND_LONG":
                self._command_long(msg)
        return got_odometry

    def _note_reject(self, rej: Rejected) -> None:
        now = time.monotonic()
        if now - self._reject_logged_s.get(rej.reason, -math.inf) >= 1.0:
            self._reject_logged_s[rej.reason] = now
            log.warning("odometry rejected: %s (%s); total %d", rej.reason.value, rej.detail,
                        self.gate.reject_counts[rej.reason])

    def _command_long(self, msg) -> None:
        lc = self.cfg.link
        if (msg.command != mavlink.MAV_CMD_COMPONENT_ARM_DISARM
                or msg.target_system != lc.system_id or msg.target_component != lc.component_id):
            return
        arm = msg.param1 >= 0.5
        result = mavlink.MAV_RESULT_ACCEPTED
        if arm:
            if self._estimate is None:
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            else:
                self._arm_requested = True
        else:
            self._disarm_requested = True
        log.info("COMPONENT_ARM_DISARM %s from %d/%d: %s", "arm" if arm else "disarm",
                 msg.get_srcSystem(), msg.get_srcComponent(), result)
        self.link.send(self.link.mav.command_ack_encode(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM, result, 0, 0, msg.get_srcSystem(),
            msg.get_srcComponent()))

    def _estimate_state(self, now_s: float) -> tuple[str, float | None]:
        if self._estimate is None:
            return "none", None
        age_s = now_s - self._estimate_read_s
        if not self._last_vehicle_odometry_ok:
            return "invalid", age_s
        if age_s > self.cfg.failsafe.stale_after_s:
            return "stale", age_s
        return "valid", age_s

    def _wait_lockstep(self) -> None:
        """Lockstep: read until the vehicle's next ODOMETRY arrives (or a wall timeout)."""
        end = time.monotonic() + LOCKSTEP_WAIT_S
        fd = self.link.fileno()
        while self._running:
            msgs = self.link.poll(256)
            if msgs and self._handle(msgs, self._vnow, time.perf_counter()):
                return
            remaining = end - time.monotonic()
            if remaining <= 0:
                return
            select.select([fd], [], [], remaining)

    # -- one cycle ------------------------------------------------------------------------
    def cycle(self, k: int, tick_s: float, deadline_s: float) -> CycleRecord:
        start_perf = time.perf_counter()
        if not self.lockstep:
            self._handle(self.link.poll(256), tick_s, start_perf)
        fs = self.failsafe
        estimate, age_s = self._estimate_state(tick_s)
        est_ok = estimate == "valid"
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
            decision = fs.begin_cycle(tick_s, est_ok, estimate, self._estimate_new)
            decision_run = decision.run_controller
            recover = decision.reinitialise
        flight_t = deadline_s - self._arm_tick_s
        ctrl = self.controller
        u_ctrl, status, ran = None, None, False
        fb_ms = 0.0
        if decision_run:
            x = np.array(self._estimate.x)
            if arming:                        # as `flightctl sim`: initialise, then feedback
                ctrl.initialize(x, flight_t, max_iter=IN_FLIGHT_INIT_ITERATIONS)
            u_ctrl = ctrl.feedback(x, flight_t)
            fb_ms = ctrl.times.feedback
            status = ctrl.last_status
            ran = True
            fs.after_feedback(tick_s, status.ok)
        u_model, armed = fs.command(u_ctrl)
        try:
            msg = self._encode(u_model, armed, tick_s)
        except CommandRejected as exc:
            log.error("command rejected (%s): failsafe", exc)
            fs.command_rejected(tick_s)
            u_model, armed = fs.command(None)
            msg = self._encode(u_model, armed, tick_s)
        self.link.send(msg)
        sent_perf = time.perf_counter()
        self.link.send_heartbeat_if_due(tick_s)
        rec = CycleRecord(k=k, tick_s=tick_s, deadline_s=deadline_s,
                          flight_t_s=flight_t if ran else None, mode=fs.mode.value,
                          estimate=estimate,
                          estimate_age_ms=None if age_s is None else age_s * 1e3,
                          latency_ms=((sent_perf - self._estimate_read_perf) * 1e3
                                      if ran and self._estimate_new else None),
                          work_ms=0.0, feedback_ms=fb_ms, armed=armed,
                          reinitialised=arming or recover,
                          command_rad_s=self._last_speeds.tolist())
        self._estimate_new = False
        if recover:
            # after the ladder command went out: the slow re-initialisation, for the next
            # cycle's flight time
            ctrl.initialize(np.array(self._estimate.x), flight_t + self.period_s,
                            max_iter=IN_FLIGHT_INIT_ITERATIONS)
            fs.recovered(tick_s)
        if ran:
            ctrl.prepare()
            t = ctrl.times
            p = ctrl.prediction
            rec.preparation_ms, rec.gains_ms, rec.tubes_ms = t.preparation, t.gains, t.tubes
            rec.qp_status = status.value
            rec.qp_relaxed = ctrl.rti.last_solve_relaxed
            rec.qp_iterations = int(p.qp_iterations)
            rec.rho_u_max = float(np.max(p.rho_u))
            rec.position = [float(v) for v in self._estimate.x[0:3]]
            if self.cfg.log_prediction and self._log_fh is not None:
                rec.prediction = {"x": np.asarray(self._estimate.x).tolist(),
                                  "u": np.asarray(u_model).tolist(), "x_pred": p.x.tolist(),
                                  "u_pred": p.u.tolist(), "rho_u": p.rho_u.tolist(),
                                  "position_tube": p.position_tube.tolist()}
        rec.work_ms = (time.perf_counter() - start_perf) * 1e3
        if self.viz is not None and ran:  # enqueue only: the logging thread does the rest
            self.viz.log_cycle(flight_t, self._estimate.x, u_model, ctrl,
                               cycle_ms=rec.work_ms, mode=fs.mode.value)
        rec.overrun = (not self.lockstep) and self.stats.is_overrun(tick_s, deadline_s,
                                                                     rec.work_ms)
        self.stats.add(rec)
        if self._log_fh is not None:
            self._log_fh.write(rec.to_json() + "\n")
        self._watchdog(rec.overrun)
        return rec

    def _encode(self, u_model, armed: bool, tick_s: float):
        u = np.clip(np.asarray(u_model, dtype=float), self.vehicle.input_min,
                    self.vehicle.input_max)
        speeds = np.clip(np.sqrt(u * self.vehicle.input_scale_rad2_s2), self.w_min, self.w_max)
        if not armed:
            speeds = np.zeros(4)
        if not np.all(np.isfinite(speeds)):
            raise CommandRejected(f"non-finite rotor speeds {speeds.tolist()}")
        msg = self.output.encode(self.link.mav, int(tick_s * 1e6), speeds, armed)
        self._last_speeds = speeds
        return msg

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
        t0 = time.monotonic()
        try:
            while self._running:
                if self.lockstep:
                    self._vnow = k * period
                    self._wait_lockstep()
                    tick = deadline = self._vnow
                else:
                    deadline = t0 + slot * period
                    delay = deadline - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    tick = time.monotonic()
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
                    self.gc.collect_in_slack(t0 + slot * period - time.monotonic(), period)
                if self._print_stats:
                    self._print_stats = False
                    self._report()
                if (self.duration_s is not None and self.failsafe.transitions
                        and deadline - self._arm_tick_s >= self.duration_s - 1e-9):
                    break                        # flown for duration_s since arming
        finally:
            self.shutdown()
        return 0

    def extra_summary(self) -> dict:
        return {
            "odometry accepted": self.gate.accepted_count,
            "odometry rejected": {r.value: n for r, n in self.gate.reject_counts.items() if n},
            "link dropped": {r.value: n for r, n in self.link.drop_counts.items() if n},
            "failsafe transitions": len(self.failsafe.transitions),
            "skipped periods": self.skipped_periods,
            "controller solver failures": self.controller.diagnostics.solver_failures,
            "controller relaxed solves": self.controller.diagnostics.relaxed_solves,
            "peer alive": self.link.peer_alive(self.clock(), self.cfg.link.peer_timeout_s),
            "realtime": self.rt_status,
        }

    def _report(self) -> None:
        summary = self.stats.summary()
        extra = self.extra_summary()
        print(format_summary(summary, extra), file=sys.stderr, flush=True)
        if self._log_fh is not None:
            self._log_fh.write(json.dumps({"summary": summary, "extra": extra},
                                          default=str) + "\n")
            self._log_fh.flush()

    def shutdown(self) -> None:
        self.notifier.stopping()
        if self.failsafe.armed:
            log.warning("stopping while armed (%s): no further commands; the vehicle "
                        "side's command-loss failsafe takes over", self.failsafe.mode.value)
        self.gc.leave_flight()
        print("flightctl serve: stopped", flush=True)
        self._report()
        for when, old, new, cause in self.failsafe.transitions:
            log.info("failsafe at %.3f: %s -> %s (%s)", when, old, new, cause)
        if self._log_fh is not None:
            self._log_fh.close()
            self._log_fh = None
        self.link.close()
        self.notifier.close()
        if self.viz is not None:
            self.viz.close()


def serve(cfg: ServiceConfig, *, arm: bool = False, lockstep: bool = False,
          duration_s: float | None = None, rerun_args=None) -> int:
    service = Service(cfg, arm=arm, lockstep=lockstep, duration_s=duration_s,
                      rerun_args=rerun_args)
    service.install_signal_handlers()
    return service.run()


__all__ = ["Mode", "Service", "serve"]
