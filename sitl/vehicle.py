"""`flightctl sitl`: the simulated vehicle behind MAVLink 2 over UDP.

The plant (`sitl.plant.Plant`, true parameters p_c + dp) receives HIL_ACTUATOR_CONTROLS (or
SET_ACTUATOR_CONTROL_TARGET), decoded with the same rotor speed mapping as the service,
and sends ODOMETRY (LOCAL_NED / BODY_FRD) and a 1 Hz HEARTBEAT.

Before the first armed command the vehicle is held at the scenario's start pose (on a
stand): the plant does not move and its time does not count as flight time.

Real time (default): the plant integrates at the odometry rate (200 Hz), holding the last
command; odometry may get noise and latency. Lockstep (tests): the plant advances one
control period per received command and then sends the new state at once, so a two-process
flight reproduces the in-process `flightctl sim` sample for sample.

Faults (`--fault KIND:AT:DURATION[:VALUE]`, times in flight seconds since arming):
stop (no odometry), delay (odometry VALUE ms late), nan (NaN position), corrupt (one
payload byte flipped, so the CRC fails).
"""

from __future__ import annotations

import json
import logging
import math
import select
import signal
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from flightctl import load_scenario
from flightctl.config import ConfigError
from flightctl.model import hover_state
from flightctl.rotors import RotorUnits
from flightctl.scenario import Scenario
from hw_interface._mavlink import mavlink
from hw_interface.actuators import CommandRejected, decode_actuator_command
from hw_interface.link import MavlinkLink
from hw_interface.odometry import encode_odometry
from sitl.plant import Plant

log = logging.getLogger("flightctl.sitl")

FAULT_KINDS = ("stop", "delay", "nan", "corrupt")
LOCKSTEP_IDLE_S = 0.2
"""Lockstep, before arming: resend the (held) state if no command came for this long."""


@dataclass(frozen=True)
class Fault:
    kind: str
    at_s: float
    duration_s: float
    value: float = 0.0

    @classmethod
    def parse(cls, text: str) -> Fault:
        parts = text.split(":")
        if len(parts) not in (3, 4) or parts[0] not in FAULT_KINDS:
            raise ValueError(f"--fault {text!r}: expected KIND:AT:DURATION[:VALUE] with KIND "
                             f"one of {', '.join(FAULT_KINDS)}")
        try:
            nums = [float(p) for p in parts[1:]]
        except ValueError:
            raise ValueError(f"--fault {text!r}: AT, DURATION, VALUE must be numbers") from None
        if nums[0] < 0 or nums[1] <= 0:
            raise ValueError(f"--fault {text!r}: need AT >= 0 and DURATION > 0 (s)")
        return cls(parts[0], nums[0], nums[1], nums[2] if len(nums) == 4 else 0.0)

    def active(self, flight_t_s: float | None) -> bool:
        return flight_t_s is not None and self.at_s <= flight_t_s < self.at_s + self.duration_s


@dataclass
class VehicleSummary:
    steps: int = 0
    commands: int = 0
    armed_commands: int = 0
    odometry_sent: int = 0
    odometry_suppressed: int = 0
    flight_time_s: float = 0.0
    event: str | None = None
    rmse_to_reference_m: float | None = None
    max_rotor_speed_rad_s: float = 0.0
    bad_commands: int = 0
    catch_up_steps: int = 0
    peer_heartbeat_seen: bool = False
    link_dropped: dict = field(default_factory=dict)
    fault_windows: list = field(default_factory=list)


class SimulatedVehicle:
    def __init__(self, scenario: Scenario, *, device: str = "udpout:127.0.0.1:14540",
                 dp=None, dp_at_s: float = 0.0, odometry_rate_hz: float = 200.0,
                 control_rate_hz: float = 50.0, lockstep: bool = False,
                 noise=(0.0, 0.0, 0.0, 0.0), latency_ms: float = 0.0,
                 faults: tuple[Fault, ...] = (), system_id: int = 1, component_id: int = 1,
                 velocity_frame: str = "body", rotor_order=(0, 1, 2, 3),
                 log_path: str | None = None, send_arm: bool = False,
                 service_component_id: int = 191, signing=None, seed: int = 0):
        self.scenario = scenario
        v = scenario.vehicle
        self.vehicle = v
        self.units = RotorUnits.of(v)
        self.lockstep = lockstep
        self.step_s = 1.0 / (control_rate_hz if lockstep else odometry_rate_hz)
        self.x0 = hover_state(scenario.start)
        self.plant = Plant(v, self.step_s, self.x0, None if dp is None else np.asarray(dp),
                           dp_at_s, aperture=scenario.aperture)
        self.link = MavlinkLink(device, system_id=system_id, component_id=component_id,
                                peer_system_id=system_id, signing=signing)
        self.noise = np.asarray(noise, dtype=float)
        self.latency_s = latency_ms * 1e-3
        self.faults = tuple(faults)
        self.velocity_frame = velocity_frame
        self.rotor_order = tuple(rotor_order)
        self.send_arm = send_arm
        self.service_component_id = service_component_id
        self.rng = np.random.default_rng(seed)
        self.u = np.zeros(4)               # model units
        self.armed = False
        self.armed_once = False
        self.t_est_s = 0.0                 # estimator time (time_usec), s
        self.arm_t_est_s: float | None = None
        self.summary = VehicleSummary()
        self._queue: deque = deque()
        self._log = open(log_path, "w") if log_path else None
        self._running = True
        self._fault_state: dict[str, bool] = {}
        self._samples_t: list[float] = []
        self._samples_r: list[np.ndarray] = []
        self._last_arm_request = -math.inf

    # -- time ----------------------------------------------------------------------------
    def flight_t(self) -> float | None:
        return None if self.arm_t_est_s is None else self.t_est_s - self.arm_t_est_s

    def stop(self) -> None:
        self._running = False

    # -- receiving -----------------------------------------------------------------------
    def _receive(self, on_command=None) -> int:
        """Apply received commands (calling `on_command` after each); return how many
        actuator commands arrived."""
        n = 0
        for msg in self.link.poll(256):
            kind = msg.get_type()
            if kind in ("HIL_ACTUATOR_CONTROLS", "SET_ACTUATOR_CONTROL_TARGET"):
                try:
                    controls, armed = decode_actuator_command(msg, self.rotor_order)
                except (CommandRejected, ValueError) as exc:
                    self.summary.bad_commands += 1
                    log.warning("bad actuator command: %s", exc)
                    continue
                n += 1
                self.summary.commands += 1
                self.armed = bool(armed)
                if armed:
                    self.summary.armed_commands += 1
                    if not self.armed_once:
                        self.armed_once = True
                        self.arm_t_est_s = self.t_est_s
                        self._sample()
                speeds = (self.units.speeds_from_controls(controls) if armed
                          else np.zeros(4))          # disarmed: stopped, not idling
                self.u = self.units.input_from_speeds(speeds)
                self.summary.max_rotor_speed_rad_s = max(self.summary.max_rotor_speed_rad_s,
                                                         float(np.max(speeds)))
                if on_command is not None:
                    on_command()
            elif kind == "HEARTBEAT":
                self.summary.peer_heartbeat_seen = True
        return n

    def _maybe_send_arm(self, now_s: float) -> None:
        if not self.send_arm or self.armed_once or now_s - self._last_arm_request < 0.5:
            return
        if not self.summary.peer_heartbeat_seen:
            return
        self._last_arm_request = now_s
        self.link.send(self.link.mav.command_long_encode(
            self.link.system_id, self.service_component_id,
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        log.info("sent COMPONENT_ARM_DISARM (arm) to %d/%d", self.link.system_id,
                 self.service_component_id)

    # -- plant ----------------------------------------------------------------------------
    def _step_plant(self) -> None:
        """One plant step: moves only once armed (held on the stand before)."""
        if self.armed_once and self.summary.event is None:
            step = self.plant.step(self.u)
            if step.event is not None:
                self.summary.event = step.event.value
                log.warning("plant event at flight t=%.3f s: %s", self.flight_t() or 0.0,
                            step.event.value)
        self.t_est_s += self.step_s
        self.summary.steps += 1
        self._sample()

    def _sample(self) -> None:
        ft = self.flight_t()
        if ft is None:
            return
        if ft < self.scenario.duration_s - 1e-9:
            self._samples_t.append(ft)
            self._samples_r.append(self.plant.x[0:3].copy())
        self.summary.flight_time_s = ft
        if self._log is not None:
            self._log.write(json.dumps({"t": round(ft, 6), "wall": time.monotonic(),
                                        "x": self.plant.x.tolist(), "u": self.u.tolist(),
                                        "armed": self.armed}) + "\n")

    # -- sending -------------------------------------------------------------------------
    def _faults_now(self) -> set[str]:
        ft = self.flight_t()
        active = {f.kind for f in self.faults if f.active(ft)}
        for kind in FAULT_KINDS:
            on = kind in active
            if on != self._fault_state.get(kind, False):
                self._fault_state[kind] = on
                self.summary.fault_windows.append({"kind": kind, "on": on, "flight_t": ft,
                                                   "wall": time.monotonic()})
                log.info("fault %s %s at flight t=%.3f", kind, "on" if on else "off", ft)
        return active

    def _odometry(self, now_s: float) -> None:
        faults = self._faults_now()
        if "stop" in faults:
            self.summary.odometry_suppressed += 1
            return
        x = self.plant.x.copy()
        if np.any(self.noise > 0):
            sigma = np.repeat(self.noise, [3, 3, 4, 3])
            x = x + self.rng.normal(0.0, 1.0, 13) * sigma
            x[6:10] /= np.linalg.norm(x[6:10])
        msg = encode_odometry(self.link.mav, self.t_est_s, x, self.velocity_frame)
        if "nan" in faults:
            msg.x = msg.y = msg.z = float("nan")
        delay = self.latency_s + max([f.value * 1e-3 for f in self.faults
                                      if f.kind == "delay" and f.kind in faults], default=0.0)
        corrupt = "corrupt" in faults
        if delay <= 0 or self.lockstep:
            self._send(msg, corrupt)
        else:
            self._queue.append((now_s + delay, msg, corrupt))

    def _send(self, msg, corrupt: bool) -> None:
        if corrupt:
            buf = bytearray(msg.pack(self.link.mav))
            buf[10 + int(self.rng.integers(0, max(1, buf[1])))] ^= 0xFF
            self.link.send_raw(bytes(buf))
        else:
            self.link.send(msg)
        self.summary.odometry_sent += 1

    def _flush_queue(self, now_s: float) -> None:
        while self._queue and self._queue[0][0] <= now_s:
            _, msg, corrupt = self._queue.popleft()
            self._send(msg, corrupt)

    def _heartbeat(self, now_s: float) -> None:
        last = getattr(self, "_hb_last", -math.inf)
        if now_s - last < 1.0:
            return
        self._hb_last = now_s
        self.link.send(self.link.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0, 0,
            mavlink.MAV_STATE_ACTIVE))

    # -- loops ---------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> VehicleSummary:
        try:
            if self.lockstep:
                self._run_lockstep(duration_s)
            else:
                self._run_realtime(duration_s)
        finally:
            self.close()
        return self.summary

    def _done(self, duration_s: float | None) -> bool:
        ft = self.flight_t()
        return not self._running or (duration_s is not None and ft is not None
                                     and ft >= duration_s - 1e-9)

    def _run_realtime(self, duration_s):
        deadline = time.monotonic()
        while not self._done(duration_s):
            now = time.monotonic()
            self._receive()
            self._heartbeat(now)
            self._maybe_send_arm(now)
            self._step_plant()
            self._odometry(now)
            self._flush_queue(now)
            deadline += self.step_s
            # plant time follows the wall clock: after a stall, integrate the missed steps
            # (holding the command) and send only the newest state
            while deadline + self.step_s <= time.monotonic() and not self._done(duration_s):
                self._step_plant()
                self.summary.catch_up_steps += 1
                deadline += self.step_s
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def _run_lockstep(self, duration_s):
        fd = self.link.fileno()
        self._heartbeat(time.monotonic())
        self._odometry(time.monotonic())
        last_activity = time.monotonic()
        while not self._done(duration_s):
            readable, _, _ = select.select([fd], [], [], LOCKSTEP_IDLE_S / 4)
            now = time.monotonic()
            self._heartbeat(now)
            self._maybe_send_arm(now)
            def advance(now=now):
                if not self._done(duration_s):
                    self._step_plant()
                    self._odometry(now)

            n = self._receive(advance) if readable else 0
            if n:
                last_activity = now
            if n == 0 and not self.armed_once and now - last_activity > LOCKSTEP_IDLE_S:
                self._step_plant()             # held on the stand: time moves, plant not
                self._odometry(now)
                last_activity = now

    def close(self) -> None:
        s = self.summary
        if self._samples_t:
            ref = self.scenario.reference(np.asarray(self._samples_t))[0]
            err = np.asarray(self._samples_r) - ref
            s.rmse_to_reference_m = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))
        s.link_dropped = {r.value: n for r, n in self.link.drop_counts.items() if n}
        if self._log is not None:
            self._log.write(json.dumps({"summary": s.__dict__}) + "\n")
            self._log.close()
            self._log = None
        self.link.close()


def install_signal_handlers(vehicle: SimulatedVehicle) -> None:
    signal.signal(signal.SIGTERM, lambda *_: vehicle.stop())
    signal.signal(signal.SIGINT, lambda *_: vehicle.stop())


def format_summary(s: VehicleSummary) -> str:
    rmse = "-" if s.rmse_to_reference_m is None else f"{s.rmse_to_reference_m:.4f} m"
    return "\n".join([
        f"flightctl sitl: flew {s.flight_time_s:.2f} s, {s.steps} plant steps, "
        f"{s.commands} commands ({s.armed_commands} armed), {s.odometry_sent} odometry sent "
        f"({s.odometry_suppressed} suppressed by faults)",
        f"  RMSE to reference: {rmse}; event: {s.event}; max rotor speed "
        f"{s.max_rotor_speed_rad_s:.1f} rad/s; bad commands {s.bad_commands}; "
        f"catch-up steps {s.catch_up_steps}",
        f"  service heartbeat seen: {s.peer_heartbeat_seen}; link dropped: {s.link_dropped}",
    ])


def main_from_args(args) -> int:
    """`flightctl sitl` (arguments from `flightctl.cli`)."""

    try:
        faults = tuple(Fault.parse(f) for f in args.fault)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    scenario = load_scenario(args.scenario)
    duration = args.duration if args.duration is not None else scenario.duration_s
    if getattr(args, "rerun", None) and not args.with_serve:
        raise ConfigError("--rerun on sitl goes with --with-serve: the service logs the "
                          "prediction and tubes")
    serve = None
    if args.with_serve:
        port = args.connect.rsplit(":", 1)[1]
        cmd = [sys.executable, "-m", "flightctl.cli", "serve", "--config", args.serve_config,
               "--arm", "--scenario", args.scenario, "--device", f"udpin:127.0.0.1:{port}",
               "--duration", str(duration)]
        if args.lockstep:
            cmd += ["--lockstep", "--rate", str(args.control_rate)]
        if args.serve_log:
            cmd += ["--log", args.serve_log]
        for words in args.rerun or ():
            cmd += ["--rerun", *words]
        serve = subprocess.Popen(cmd)
        print(f"flightctl sitl: started serve (pid {serve.pid}): {' '.join(cmd)}", flush=True)
    signing = None
    if args.signing_key:
        from pathlib import Path

        from hw_interface.signing import SigningConfig
        if not args.signing_timestamp:
            raise ConfigError("--signing-key needs --signing-timestamp")
        signing = SigningConfig(Path(args.signing_key), Path(args.signing_timestamp))
    vehicle = SimulatedVehicle(
        scenario, device=args.connect, dp=args.dp, dp_at_s=args.dp_at,
        odometry_rate_hz=args.rate, control_rate_hz=args.control_rate,
        lockstep=args.lockstep, noise=args.noise, latency_ms=args.latency_ms, faults=faults,
        velocity_frame=args.velocity_frame, log_path=args.log, send_arm=args.send_arm,
        signing=signing)
    install_signal_handlers(vehicle)
    try:
        summary = vehicle.run(duration)
    finally:
        if serve is not None:
            try:
                serve.wait(timeout=10)
            except subprocess.TimeoutExpired:
                serve.terminate()
                serve.wait(timeout=10)
    print(format_summary(summary), flush=True)
    return 0 if summary.event is None else 1
