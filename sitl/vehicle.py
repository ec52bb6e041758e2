"""`flightctl sitl`: the simulated vehicle behind MAVLink 2 over UDP.

The plant (`sitl.plant.Plant`, true parameters p_c + dp) receives HIL_ACTUATOR_CONTROLS (or
SET_ACTUATOR_CONTROL_TARGET), decoded with the same rotor speed mapping as the service,
and sends, as an autopilot with an external estimate does: ODOMETRY (LOCAL_NED / BODY_FRD,
the external estimate: motion capture or VIO, `--noise`), ATTITUDE_QUATERNION (its IMU
attitude and rates, at the odometry rate) and VFR_HUD (barometric height and climb rate,
50 Hz), each with its own noise and bias (`ImuBaroNoise`), and a HEARTBEAT (1 Hz and on
every mode change).

Command-loss failsafe (`VehicleMode`), as PX4's offboard loss or ArduPilot's GCS/companion
failsafe set to land: OFFBOARD follows the commands; when no valid armed actuator command
has arrived for `command_timeout_s` (0.1 s), or the onboard computer asks for it with
MAV_CMD_NAV_LAND, the vehicle enters FAILSAFE: it flies `LevelRegulator` (the same
level-and-descend regulator as the service) on its own IMU attitude and barometric climb
rate, levels and descends at `failsafe_descent_m_s`, says so (HEARTBEAT system_status
CRITICAL, STATUSTEXT) and disarms on touchdown (LANDED). Commands back within the timeout
are simply followed; after FAILSAFE only an explicit re-arm (COMPONENT_ARM_DISARM to the
vehicle) returns to OFFBOARD. Before the timeout, a stale command is held only while the
vehicle is calm (`COMMAND_HOLD_S`, `HOLD_TILT_DEG`, `HOLD_RATE_RAD_S`): a command older than
30 ms on a vehicle tilted beyond 30 deg or turning faster than 3 rad/s gives way to the
same regulator at climb rate 0 ("own-loop", listed with the vehicle's modes), until a fresh
command comes back (followed again) or the timeout engages FAILSAFE on the same plan.
Without a position fix it drifts, as a real one does.

The outcome is judged from the plant's true state (`FlightOutcome`, `--json OUT`): the
plant has a ground (`sitl.ground`); a touchdown within the vehicle's `ground` limits
(default tilt <= 20 deg and vertical and horizontal speed <= 1 m/s) is `landed`, any
other `crashed`; a flight that reaches its duration in the air and in nominal control is
`completed`; one still airborne `FAILSAFE_GRACE_S` after it is `timeout`. A touchdown in
OFFBOARD (the service landing it) keeps the vehicle on the ground, following the
commands, until the service disarms it; a touchdown in the vehicle's own failsafe
disarms it at once.

Before the first armed command the vehicle is held at the scenario's start pose (on a
stand): the plant does not move and its time does not count as flight time. With
`ground_start` (`--ground-start`) it rests on the ground below the start instead, and a
sortie (arm, take off, fly, land, disarm; `flightctl.service.phases`) ends once it is
disarmed on the ground.

Real time (default): the plant integrates at the odometry rate (200 Hz), holding the last
command; odometry may get noise and latency. Lockstep (tests): the plant advances one
control period per received command and then sends the new state at once, so a two-process
flight reproduces the in-process `flightctl sim` sample for sample.

Faults (`--fault KIND:AT:DURATION[:VALUE]`, times in flight seconds since arming):
stop (no odometry; everything else flows: mocap/VIO loss), freeze (odometry with advancing
time but the values of the fault's start: a stuck estimator), attitude-stop (no odometry
and no ATTITUDE_QUATERNION), blackout (no traffic either way: radio or cable loss), delay
(odometry VALUE ms late), nan (NaN position), corrupt (one payload byte flipped, so the CRC
fails). With `--with-serve`, `--kill-serve-at T` sends SIGKILL to the service at flight
time T.

With `--with-serve` the service ends with the vehicle, however the vehicle ends
(`sitl.lifetime`; SIGTERM/SIGINT end it at once), and a service that fails, or ends before it
armed the vehicle, ends the vehicle with an error (a lockstep vehicle whose service was gone
before arming once waited on its stand for 1 h 50 min).
"""

from __future__ import annotations

import enum
import json
import logging
import math
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from flightctl import inputs, load_scenario
from flightctl.cli_common import INTERRUPTED_EXIT
from flightctl.config import ConfigError
from flightctl.model import hover_state
from flightctl.rotors import RotorUnits
from flightctl.scenario import Scenario
from flightctl.service.clearance import Clearance
from flightctl.service.degraded import (
    DeadReckoning,
    GuidedDescent,
    LevelRegulator,
    RegulatorInput,
    tilt_rad,
)
from flightctl.service.failsafe import parse_announcement
from flightctl.service.phases import MISSION_ANNOUNCEMENT, PHASE_ANNOUNCEMENT, ground_state
from hw_interface._mavlink import mavlink
from hw_interface.actuators import CommandRejected, decode_actuator_command
from hw_interface.autopilot import (
    encode_attitude_quaternion,
    encode_statustext,
    encode_vfr_hud,
    statustext_of,
)
from hw_interface.link import MavlinkLink
from hw_interface.odometry import encode_odometry
from sitl.lifetime import die_with_parent
from sitl.plant import Plant, PlantEvent

log = logging.getLogger("flightctl.sitl")


class FaultKind(enum.Enum):
    STOP = "stop"
    FREEZE = "freeze"
    ATTITUDE_STOP = "attitude-stop"
    BLACKOUT = "blackout"
    DELAY = "delay"
    NAN = "nan"
    CORRUPT = "corrupt"


FAULT_KINDS = tuple(k.value for k in FaultKind)
NO_ODOMETRY = {FaultKind.STOP, FaultKind.ATTITUDE_STOP, FaultKind.BLACKOUT}
AIDING_LOSS = {FaultKind.STOP, FaultKind.FREEZE, FaultKind.ATTITUDE_STOP, FaultKind.BLACKOUT}
"""Faults that take the external estimate away from the autopilot's own EKF as well."""
EKF_VELOCITY_NOISE_M_S = 0.03
EKF_POSITION_NOISE_M = 0.01
EKF_DEAD_RECKONING_S = 1.0
"""The autopilot's EKF velocity and position: truth + noise while aided, dead-reckoned
(the velocity believed for 1 s) after."""
STREAM_COMMANDS = 5
ARMING_COMMAND_TIMEOUT_S = 1.0
"""In real time, until 5 armed commands have come (the stream is established, as PX4 wants
a setpoint stream before offboard), the command timeout is 1 s: the service's arming cycle
initialises its controller and may take a few hundred ms on a loaded machine. Lockstep
needs no such grace."""
KILL = "kill"
"""Fault-window name of `--kill-serve-at`."""

ARMED_NOISE_STREAM = 1
"""The noise generator's stream from arming on: `np.random.default_rng([seed, 1])`."""
LOCKSTEP_IDLE_S = 0.2
"""Lockstep, before arming: with no command for this long (wall), resend the held state."""
LOCKSTEP_ARMED_IDLE_S = 2.0
"""Lockstep, armed: with no command for this long (wall) the service is taken to be gone
(killed, or a blackout) and the vehicle steps on its own, so its command-loss failsafe
runs in plant time. Long enough that a service starved by a loaded machine is not."""

HEIGHT_SOURCE_DIVIDER = 4
"""VFR_HUD goes out every 4th plant step (50 Hz at the 200 Hz odometry rate)."""

FAILSAFE_GRACE_S = 15.0
"""After the scenario's duration a vehicle still in a failsafe gets this long to land."""

COMMAND_HOLD_S = 0.03
HOLD_TILT_DEG = 30.0
HOLD_RATE_RAD_S = 3.0
"""The last actuator command is held (until `command_timeout_s`) only while the vehicle is
calm: once it is older than COMMAND_HOLD_S (a command period and a half at 50 Hz) with
the tilt above HOLD_TILT_DEG or a roll/pitch rate above HOLD_RATE_RAD_S, the autopilot's
own attitude loop flies (level, hold the height) until a fresh command comes back or the
timeout engages the failsafe proper. A rotor command, unlike an attitude setpoint, is open
loop: held for the 0.1 s timeout in the middle of the aperture's pitch-up (blackout or kill
at 0.05-0.1 s) it tilted the vehicle past 90 deg. PX4's offboard loss holds the last
setpoint for COM_OF_LOSS_T but its attitude and rate loops keep flying underneath, and its
failure detector flags roll/pitch beyond FD_FAIL_R/FD_FAIL_P (60 deg); ArduCopter's guided
mode levels the vehicle when no attitude target came within its timeout."""


class VehicleMode(enum.Enum):
    STAND = "stand"          # never armed: held at the start pose
    OFFBOARD = "offboard"    # following the onboard computer's commands
    FAILSAFE = "failsafe"    # own attitude-stabilised descent
    LANDED = "landed"        # touched down, disarmed

    @property
    def system_status(self) -> int:
        return {VehicleMode.STAND: mavlink.MAV_STATE_STANDBY,
                VehicleMode.OFFBOARD: mavlink.MAV_STATE_ACTIVE,
                VehicleMode.FAILSAFE: mavlink.MAV_STATE_CRITICAL,
                VehicleMode.LANDED: mavlink.MAV_STATE_STANDBY}[self]


class Outcome(enum.Enum):
    COMPLETED = "completed"
    LANDED = "landed"
    CRASHED = "crashed"
    TIMEOUT = "timeout"


@dataclass(frozen=True)
class ImuBaroNoise:
    """Noise (std per sample) and bias (constant per flight, random direction) of the
    autopilot's own sensors; defaults typical of a small autopilot's IMU and barometer."""

    attitude_noise_rad: float = 0.005
    attitude_bias_rad: float = 0.009
    gyro_noise_rad_s: float = 0.02
    gyro_bias_rad_s: float = 0.01
    height_noise_m: float = 0.1
    height_bias_m: float = 0.2
    climb_noise_m_s: float = 0.05

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (math.isfinite(value) and 0.0 <= value <= 10.0):
                raise ConfigError(f"{name}: expected a number in [0, 10], got {value}")


@dataclass(frozen=True)
class Fault:
    kind: FaultKind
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
        if not all(math.isfinite(n) for n in nums) or nums[0] < 0 or nums[1] <= 0:
            raise ValueError(f"--fault {text!r}: AT and DURATION must be finite, "
                             f"AT >= 0 and DURATION > 0 (s)")
        return cls(FaultKind(parts[0]), nums[0], nums[1], nums[2] if len(nums) == 4 else 0.0)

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
    outcome: str | None = None
    touchdown: dict | None = None
    max_tilt_deg_after_fault: float | None = None
    vehicle_modes: list = field(default_factory=list)
    service_modes: list = field(default_factory=list)
    reaction_ms: float | None = None
    reacted_by: str | None = None
    vehicle_reaction_ms: float | None = None


def hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a (x) b of two scalar-first quaternions (one pair; `frames.quat_multiply` takes
    stacks and costs ten times more at the plant's 200 Hz)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def small_rotation(theta: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector theta (rad)."""
    angle = float(np.linalg.norm(theta))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * theta / angle])


class SimulatedVehicle:
    def __init__(self, scenario: Scenario, *, device: str = "udpout:127.0.0.1:14540",
                 dp=None, dp_at_s: float = 0.0, odometry_rate_hz: float = 200.0,
                 control_rate_hz: float = 50.0, lockstep: bool = False,
                 noise=(0.0, 0.0, 0.0, 0.0), latency_ms: float = 0.0,
                 faults: tuple[Fault, ...] = (), system_id: int = 1, component_id: int = 1,
                 velocity_frame: str = "body", rotor_order=(0, 1, 2, 3),
                 log_path: str | None = None, send_arm: bool = False,
                 service_component_id: int = 191, signing=None, seed: int = 0,
                 sensors: ImuBaroNoise = ImuBaroNoise(), command_timeout_s: float = 0.1,
                 failsafe_descent_m_s: float = 0.5, command_hold_s: float = COMMAND_HOLD_S,
                 kill_serve: tuple[float, Callable[[], None]] | None = None,
                 ground_start: bool = False):
        self.scenario = scenario
        v = scenario.vehicle
        self.vehicle = v
        self.units = RotorUnits.of(v)
        self.lockstep = lockstep
        self.step_s = 1.0 / (control_rate_hz if lockstep else odometry_rate_hz)
        self.ground_start = ground_start
        self.x0 = ground_state(scenario) if ground_start else hover_state(scenario.start)
        self.plant = Plant(v, self.step_s, self.x0, None if dp is None else np.asarray(dp),
                           dp_at_s, aperture=scenario.aperture,
                           floor_z_m=scenario.envelope.floor_z_m, ground=v.ground)
        self.mission_start_t: float | None = None   # flight time of the service's MISSION
        self._service_phase: str | None = None      # its last phase announcement
        self._max_height_m = float(self.x0[2])
        self._takeoff_max_m: float | None = None   # highest in TAKEOFF and the HOLD after
        self.link = MavlinkLink(device, system_id=system_id, component_id=component_id,
                                peer_system_id=system_id, signing=signing)
        self.noise = np.asarray(noise, dtype=float)
        self.latency_s = latency_ms * 1e-3
        self.faults = tuple(faults)
        self.velocity_frame = velocity_frame
        self.rotor_order = tuple(rotor_order)
        self.send_arm = send_arm
        self.service_component_id = service_component_id
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.sensors = sensors
        self._attitude_bias = self._random_direction(sensors.attitude_bias_rad)
        self._gyro_bias = self._random_direction(sensors.gyro_bias_rad_s)
        self._height_bias = sensors.height_bias_m * (1 if self.rng.random() < 0.5 else -1)
        if not 0.01 <= command_timeout_s <= 10.0:
            raise ConfigError(f"command_timeout_s: expected a number in [0.01, 10] (s), "
                              f"got {command_timeout_s}")
        if not 0.1 <= failsafe_descent_m_s <= 3.0:
            raise ConfigError(f"failsafe_descent_m_s: expected a number in [0.1, 3] (m/s), "
                              f"got {failsafe_descent_m_s}")
        if not 0.0 < command_hold_s <= command_timeout_s:
            raise ConfigError(f"command_hold_s: expected a number in (0, command_timeout_s = "
                              f"{command_timeout_s:g}] (s), got {command_hold_s}")
        self.command_timeout_s = command_timeout_s
        self.command_hold_s = command_hold_s
        self.failsafe_descent_m_s = failsafe_descent_m_s
        self._bridging = False       # OFFBOARD, command stale and vehicle not calm: own loop
        self._take_over_due = False  # its own loop starts flying: plan at this step's state
        self.regulator = LevelRegulator(v, self.step_s)
        # its fence: the scene's aperture wall and keep-out boxes (as an autopilot's
        # exclusion zones), kept clear of by its failsafe as by the service's
        self.guide = GuidedDescent(self.regulator, Clearance.of_scenario(scenario))
        self.ekf_velocity = DeadReckoning(v, EKF_DEAD_RECKONING_S)
        self.kill_serve = kill_serve
        self.mode = VehicleMode.STAND
        self.u = np.zeros(4)               # model units
        self.armed = False
        self.armed_once = False
        self.t_est_s = 0.0                 # estimator time (time_usec), s
        self.arm_t_est_s: float | None = None
        self.summary = VehicleSummary()
        self._queue: deque = deque()
        self._log = open(log_path, "w") if log_path else None
        self._running = True
        self.interrupted = False   # stopped by SIGINT (Ctrl-C): the command exits 130
        self.signalled = False     # stopped by SIGINT or SIGTERM: its service is ended at once
        self._fault_state: dict[str, bool] = {}
        self._active: set[FaultKind] = set()
        self._frozen_x: np.ndarray | None = None
        self._samples_t: list[float] = []
        self._samples_r: list[np.ndarray] = []
        self._last_arm_request = -math.inf
        self._last_command_t: float | None = None      # flight time of the last valid one
        self._last_odometry_t: float | None = None
        self._last_valid_odometry_t_before_fault = 0.0
        self._fault_onset_t: float | None = None
        self._service_failsafe_seen = False      # its STATUSTEXT; the next command reacts
        self._service_mode: str | None = None
        self._killed = False
        self._hb_last = -math.inf
        self._imu_sample: tuple[np.ndarray, np.ndarray] | None = None

    def _random_direction(self, magnitude: float) -> np.ndarray:
        d = self.rng.normal(size=3)
        return magnitude * d / np.linalg.norm(d)

    # -- time ----------------------------------------------------------------------------
    def flight_t(self) -> float | None:
        return None if self.arm_t_est_s is None else self.t_est_s - self.arm_t_est_s

    def stop(self, interrupted: bool = False, signalled: bool = False) -> None:
        self._running = False
        self.interrupted |= interrupted
        self.signalled |= signalled or interrupted

    # -- modes ---------------------------------------------------------------------------
    def _set_mode(self, mode: VehicleMode, why: str) -> None:
        if mode is self.mode:
            return
        ft = self.flight_t()
        log.warning("vehicle %s -> %s at flight t=%.3f s (%s)", self.mode.value, mode.value,
                    ft or 0.0, why)
        self.summary.vehicle_modes.append({"t": ft, "wall": time.monotonic(),
                                           "from": self.mode.value, "to": mode.value,
                                           "why": why})
        self.mode = mode
        if mode is VehicleMode.FAILSAFE:
            self.armed = True
            if not self._bridging:   # else the plan made when the own loop took over holds
                self._take_over_due = True
            self._bridging = False
            self._vehicle_reacted(ft)
        if mode is VehicleMode.LANDED:
            self.armed = False
            self.u = np.zeros(4)
        if not self._blackout():
            self._send_heartbeat(time.monotonic())
            self.link.send(encode_statustext(self.link.mav, f"vehicle {mode.value}: {why}"))

    def _note_reaction(self, by: str) -> None:
        """First failsafe command after the first fault, measured in flight (plant) time
        from the last valid odometry the vehicle sent before it (loopback: what the service
        last received). Plant time follows the wall clock in real time and the commands in
        lockstep, so the figure means the same in both."""
        ft = self.flight_t()
        if self.summary.reaction_ms is not None or self._fault_onset_t is None or ft is None:
            return
        self.summary.reaction_ms = (ft - self._last_valid_odometry_t_before_fault) * 1e3
        self.summary.reacted_by = by

    def _check_command_timeout(self) -> None:
        ft = self.flight_t()
        # lockstep: plant time only moves with the commands, so a slow arming cycle cannot
        # look like a command loss and the timeout holds from the first command (a kill
        # 0.05 s after arming held the controller's first, full-pitch command for 1 s)
        stream = self.lockstep or self.summary.armed_commands >= STREAM_COMMANDS
        timeout = self.command_timeout_s if stream else ARMING_COMMAND_TIMEOUT_S
        if (self.mode is VehicleMode.OFFBOARD and self.armed and ft is not None
                and self._last_command_t is not None
                and ft - self._last_command_t >= timeout - 1e-9):
            self._set_mode(VehicleMode.FAILSAFE, "command loss")

    def _check_command_hold(self, ft: float | None, q: np.ndarray, omega: np.ndarray) -> None:
        """Stop holding a stale command when the vehicle is not calm (`COMMAND_HOLD_S`)."""
        if (self._bridging or self.mode is not VehicleMode.OFFBOARD or not self.armed
                or ft is None or self._last_command_t is None
                or ft - self._last_command_t <= self.command_hold_s + 1e-9):
            return
        tilt_deg = math.degrees(tilt_rad(q))
        rate = float(np.hypot(omega[0], omega[1]))
        if tilt_deg <= HOLD_TILT_DEG and rate <= HOLD_RATE_RAD_S:
            return
        self._bridging = True
        self._take_over_due = True
        why = (f"command {1e3 * (ft - self._last_command_t):.0f} ms old at tilt "
               f"{tilt_deg:.0f} deg, rate {rate:.1f} rad/s: own attitude loop")
        log.warning("vehicle at flight t=%.3f s: %s", ft, why)
        self.summary.vehicle_modes.append({"t": ft, "wall": time.monotonic(),
                                           "from": self.mode.value, "to": "own-loop",
                                           "why": why})
        self._vehicle_reacted(ft)
        if not self._blackout():
            self.link.send(encode_statustext(self.link.mav, f"vehicle own-loop: {why}"))

    def _vehicle_reacted(self, ft: float | None) -> None:
        """Its own loop flies from now on: the first time, its reaction to the command loss."""
        if (self.summary.vehicle_reaction_ms is None and self._last_command_t is not None
                and ft is not None):
            self.summary.vehicle_reaction_ms = (ft - self._last_command_t) * 1e3
        self._note_reaction("vehicle")

    # -- receiving -----------------------------------------------------------------------
    def _blackout(self) -> bool:
        return FaultKind.BLACKOUT in self._active

    def _receive(self, on_command=None) -> int:
        """Apply received commands (calling `on_command` after each); return how many
        actuator commands arrived."""
        msgs = self.link.poll(256)
        if self._blackout():
            return 0
        n = 0
        for msg in msgs:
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
                if self._service_failsafe_seen:
                    self._note_reaction("service")
                if self.mode in (VehicleMode.FAILSAFE, VehicleMode.LANDED):
                    continue               # only an explicit re-arm gives control back
                self.armed = bool(armed)
                if not armed and self.armed_once:
                    self._disarmed_on_the_ground()
                if armed:
                    self.summary.armed_commands += 1
                    self._last_command_t = self.flight_t() if self.armed_once else 0.0
                    if self._bridging:
                        self._bridging = False
                        log.warning("vehicle: command back at flight t=%.3f s, following it",
                                    self._last_command_t)
                    if not self.armed_once:
                        self.armed_once = True
                        # the flight's noise from a stream of its own: on the stand the
                        # samples drawn depend on how long the service took to arm (wall
                        # time), which made lockstep flights differ run to run (a kill at
                        # the aperture's gap went through the wall in 3 of 12 runs)
                        self.rng = np.random.default_rng([self.seed, ARMED_NOISE_STREAM])
                        self._imu_sample = self.imu()
                        self.arm_t_est_s = self.t_est_s
                        self._last_command_t = 0.0
                        self._set_mode(VehicleMode.OFFBOARD, "armed command")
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
            elif kind == "STATUSTEXT":
                self._service_text(statustext_of(msg))
            elif kind == "COMMAND_LONG":
                self._command_long(msg)
        return n

    def _service_text(self, text: str) -> None:
        if text.startswith(PHASE_ANNOUNCEMENT):
            self._service_phase = text[len(PHASE_ANNOUNCEMENT):].split(":", 1)[0]
        if (text.startswith(MISSION_ANNOUNCEMENT) and self.mission_start_t is None
                and self.flight_t() is not None):
            self.mission_start_t = self.flight_t()
        parsed = parse_announcement(text)
        if parsed is None:
            return
        mode, failsafe = parsed
        self._service_mode = mode
        self.summary.service_modes.append({"t": self.flight_t(), "wall": time.monotonic(),
                                           "text": text})
        if failsafe and self._fault_onset_t is not None:
            self._service_failsafe_seen = True

    def _command_long(self, msg) -> None:
        if msg.target_system != self.link.system_id or msg.target_component not in (
                0, self.link.mav.srcComponent):
            return
        if msg.command == mavlink.MAV_CMD_NAV_LAND:
            if self.mode is VehicleMode.OFFBOARD:
                self._note_reaction("service hand-over")
                self._set_mode(VehicleMode.FAILSAFE, "land requested by the onboard computer")
        elif (msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and msg.param1 >= 0.5
              and self.mode is VehicleMode.FAILSAFE):
            self._last_command_t = self.flight_t()
            self._set_mode(VehicleMode.OFFBOARD, "re-armed")
        else:
            return
        self.link.send(self.link.mav.command_ack_encode(
            msg.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, msg.get_srcSystem(),
            msg.get_srcComponent()))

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

    # -- the autopilot's own sensors -------------------------------------------------------
    def imu(self) -> tuple[np.ndarray, np.ndarray]:
        """(q_enu_flu, omega_flu): true attitude and rates with the IMU's noise and bias."""
        s, x = self.sensors, self.plant.x
        theta = self._attitude_bias + self.rng.normal(0.0, 1.0, 3) * s.attitude_noise_rad
        q = hamilton(x[6:10], small_rotation(theta))
        omega = x[10:13] + self._gyro_bias + self.rng.normal(0.0, 1.0, 3) * s.gyro_noise_rad_s
        return q / np.linalg.norm(q), omega

    def baro(self) -> tuple[float, float]:
        """(height above the ground, climb rate): truth with the barometer's noise/bias."""
        s, x = self.sensors, self.plant.x
        return (float(x[2]) + self._height_bias + float(self.rng.normal()) * s.height_noise_m,
                float(x[5]) + float(self.rng.normal()) * s.climb_noise_m_s)

    # -- plant ----------------------------------------------------------------------------
    def _step_plant(self, check_command_timeout: bool = True) -> None:
        """One plant step: moves only once armed (held on the stand before).

        Catch-up steps (real time, after this process was descheduled) do not check the
        command timeout: the commands that came meanwhile are still unread in the socket,
        so the stall of the simulator itself would look like a command loss."""
        if check_command_timeout:
            self._check_command_timeout()
        ft = self.flight_t()
        # the IMU sample of the state this step starts from (taken at the end of the last
        # step, when it was also sent): the failsafe flies on it
        q, omega = self._imu_sample if self._imu_sample is not None else self.imu()
        if ft is not None:
            if self._active & AIDING_LOSS:
                self.ekf_velocity.propagate(ft, q, self.u)
            else:
                x = self.plant.x
                self.ekf_velocity.measured(
                    x[3:5] + self.rng.normal(0.0, EKF_VELOCITY_NOISE_M_S, 2), ft,
                    x[0:2] + self.rng.normal(0.0, EKF_POSITION_NOISE_M, 2), q)
                self.guide.height_fixed(x[2] + self.rng.normal(0.0, EKF_POSITION_NOISE_M), ft,
                                        x[5] + self.rng.normal(0.0, EKF_VELOCITY_NOISE_M_S))
        self._check_command_hold(ft, q, omega)
        if self.mode is VehicleMode.FAILSAFE or self._bridging:
            _, climb = self.baro()
            ekf = self.ekf_velocity
            if self._take_over_due:
                # planned on this step's EKF state and the height brought to now on the
                # climb rate (planned at the mode change, before this step's update and on
                # the height of the last aided fix, the plan saw the aperture's pitch-up
                # 0.06-0.13 m low and up to 0.06 m behind: STOP_SHORT below a gap the
                # vehicle was already flying through)
                self.guide.advance_height(ft, climb)
                self.guide.take_over(ekf)
                self._take_over_due = False
            self.u = self.guide.command(
                RegulatorInput(q, omega, ekf.velocity_enu, climb, ekf.displacement_enu),
                -self.failsafe_descent_m_s if self.mode is VehicleMode.FAILSAFE else 0.0,
                ft, ekf)
        if self.armed_once and self.summary.event is None:
            step = self.plant.step(self.u)
            if step.event is not None:
                self._plant_event(step.event)
            if self._fault_onset_t is not None:
                tilt = math.degrees(tilt_rad(self.plant.x[6:10]))
                prev = self.summary.max_tilt_deg_after_fault
                self.summary.max_tilt_deg_after_fault = tilt if prev is None else max(prev,
                                                                                      tilt)
        self.t_est_s += self.step_s
        # sampled after the step, so that ATTITUDE_QUATERNION carries the attitude at its
        # own time stamp (a sample one step old flew the service's regulator 20 ms late in
        # lockstep: its rate loop chattered and the descent sank at 1 m/s)
        self._imu_sample = self.imu()
        self.summary.steps += 1
        self._sample()

    def _plant_event(self, event: PlantEvent) -> None:
        ft = self.flight_t() or 0.0
        log.warning("plant event at flight t=%.3f s: %s", ft, event.value)
        if event not in (PlantEvent.TOUCHDOWN, PlantEvent.GROUND_COLLISION):
            self.summary.event = event.value
            self.summary.outcome = Outcome.CRASHED.value
            return
        td = self.plant.touchdowns[-1]
        td.t_s, td.mode = ft, self.mode.value
        first = self.summary.touchdown
        if first is None or not td.landed:   # the first contact (a hop after it is slower)
            self.summary.touchdown = asdict(td)
        if first is None or not td.landed:
            self.summary.outcome = (Outcome.LANDED if td.landed else Outcome.CRASHED).value
        if td.landed and self.mode is VehicleMode.OFFBOARD and self._service_landing():
            return      # the service lands it: on the ground, following it until disarmed
        self.summary.event = event.value
        self._set_mode(VehicleMode.LANDED, f"touchdown at {td.vertical_speed_m_s:.2f} "
                       f"m/s, tilt {td.tilt_deg:.0f} deg")

    def _service_landing(self) -> bool:
        """The service announced its LAND phase and no failsafe since (its own DESCEND
        expects the vehicle's land detector to disarm, as before phases)."""
        return self._service_phase == "land" and not self._in_failsafe()

    def _disarmed_on_the_ground(self) -> None:
        """The service disarmed the vehicle after landing it: the sortie is over."""
        if self.summary.touchdown is not None and self.plant.on_ground:
            self.summary.event = PlantEvent.TOUCHDOWN.value
            self._set_mode(VehicleMode.LANDED, "disarmed on the ground")

    def _sample(self) -> None:
        ft = self.flight_t()
        if ft is None:
            return
        if ft < self.scenario.duration_s - 1e-9 or self.ground_start:
            self._samples_t.append(ft)
            self._samples_r.append(self.plant.x[0:3].copy())
        self.summary.flight_time_s = ft
        self._max_height_m = max(self._max_height_m, float(self.plant.x[2]))
        if self._service_phase in ("takeoff", "hold") and self.mission_start_t is None:
            self._takeoff_max_m = max(self._takeoff_max_m or -math.inf, float(self.plant.x[2]))
        if self._log is not None:
            self._log.write(json.dumps({"t": round(ft, 6), "wall": time.monotonic(),
                                        "x": self.plant.x.tolist(), "u": self.u.tolist(),
                                        "armed": self.armed, "mode": self.mode.value}) + "\n")

    # -- sending -------------------------------------------------------------------------
    def _faults_now(self) -> set[FaultKind]:
        ft = self.flight_t()
        active = {f.kind for f in self.faults if f.active(ft)}
        for kind in FaultKind:
            on = kind in active
            if on != self._fault_state.get(kind.value, False):
                self._fault_state[kind.value] = on
                self._window(kind.value, on, ft)
        if (self.kill_serve is not None and not self._killed and ft is not None
                and ft >= self.kill_serve[0]):
            self._killed = True
            self._window(KILL, True, ft)
            self.kill_serve[1]()
        self._active = active
        return active

    def _window(self, kind: str, on: bool, ft: float | None) -> None:
        self.summary.fault_windows.append({"kind": kind, "on": on, "flight_t": ft,
                                           "wall": time.monotonic()})
        log.info("fault %s %s at flight t=%.3f", kind, "on" if on else "off", ft)
        if on and self._fault_onset_t is None:
            self._fault_onset_t = ft
            self._last_valid_odometry_t_before_fault = (
                self._last_odometry_t if self._last_odometry_t is not None else ft)

    def _telemetry(self, now_s: float) -> None:
        """This step's ODOMETRY, ATTITUDE_QUATERNION and (every few steps) VFR_HUD."""
        faults = self._faults_now()
        if FaultKind.BLACKOUT in faults:
            self.summary.odometry_suppressed += 1
            return
        self._odometry(now_s, faults)       # first: in lockstep the service cycles on it
        if FaultKind.ATTITUDE_STOP not in faults:
            q, omega = self._imu_sample if self._imu_sample is not None else self.imu()
            self.link.send(encode_attitude_quaternion(self.link.mav, self.t_est_s, q, omega))
        if self.summary.steps % HEIGHT_SOURCE_DIVIDER == 0 or self.lockstep:
            height, climb = self.baro()
            self.link.send(encode_vfr_hud(self.link.mav, height, climb))

    def _odometry(self, now_s: float, faults: set[FaultKind]) -> None:
        if faults & NO_ODOMETRY:
            self.summary.odometry_suppressed += 1
            return
        x = self.plant.x.copy()
        if np.any(self.noise > 0):
            sigma = np.repeat(self.noise, [3, 3, 4, 3])
            x = x + self.rng.normal(0.0, 1.0, 13) * sigma
            x[6:10] /= np.linalg.norm(x[6:10])
        if FaultKind.FREEZE in faults:     # a stuck estimator: its last output, new times
            if self._frozen_x is None:
                self._frozen_x = x
            x = self._frozen_x
        else:
            self._frozen_x = None
        msg = encode_odometry(self.link.mav, self.t_est_s, x, self.velocity_frame)
        if FaultKind.NAN in faults:
            msg.x = msg.y = msg.z = float("nan")
        delay = self.latency_s + max([f.value * 1e-3 for f in self.faults
                                      if f.kind is FaultKind.DELAY and f.kind in faults],
                                     default=0.0)
        corrupt = FaultKind.CORRUPT in faults
        if not (faults & {FaultKind.FREEZE, FaultKind.NAN, FaultKind.CORRUPT}):
            self._last_odometry_t = self.flight_t()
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
            if not self._blackout():
                self._send(msg, corrupt)

    def _heartbeat(self, now_s: float) -> None:
        if now_s - self._hb_last >= 1.0 and not self._blackout():
            self._send_heartbeat(now_s)

    def _send_heartbeat(self, now_s: float) -> None:
        self._hb_last = now_s
        self.link.send(self.link.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0, 0,
            self.mode.system_status))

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

    def _in_failsafe(self) -> bool:
        """The vehicle's own failsafe flies, or the service announced one of its own."""
        if self.mode is VehicleMode.FAILSAFE:
            return True
        parsed = None if self._service_mode is None else parse_announcement(
            f"flightctl {self._service_mode}: ")
        return parsed is not None and parsed[1]

    def _done(self, duration_s: float | None) -> bool:
        ft = self.flight_t()
        if not self._running or self.summary.event is not None:
            return True
        if duration_s is None or ft is None or ft < duration_s - 1e-9:
            return False
        if not self._in_failsafe() or not (self.faults or self.kill_serve):
            return True
        return ft >= duration_s + FAILSAFE_GRACE_S - 1e-9

    def _run_realtime(self, duration_s):
        deadline = time.monotonic()
        while not self._done(duration_s):
            now = time.monotonic()
            self._receive()
            self._heartbeat(now)
            self._maybe_send_arm(now)
            self._step_plant()
            self._telemetry(now)
            self._flush_queue(now)
            deadline += self.step_s
            # plant time follows the wall clock: after a stall, integrate the missed steps
            # (holding the command) and send only the newest state
            while deadline + self.step_s <= time.monotonic() and not self._done(duration_s):
                self._step_plant(check_command_timeout=False)
                self.summary.catch_up_steps += 1
                deadline += self.step_s
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def _run_lockstep(self, duration_s):
        fd = self.link.fileno()
        self._heartbeat(time.monotonic())
        self._telemetry(time.monotonic())
        last_activity = time.monotonic()
        while not self._done(duration_s):
            free_running = self.mode is VehicleMode.FAILSAFE
            readable, _, _ = select.select([fd], [], [],
                                           0.0 if free_running else LOCKSTEP_IDLE_S / 4)
            now = time.monotonic()
            self._heartbeat(now)
            self._maybe_send_arm(now)

            def advance(now=now):
                if not self._done(duration_s):
                    self._step_plant()
                    self._telemetry(now)

            n = self._receive(advance) if readable else 0
            if n and self.mode is not VehicleMode.FAILSAFE:
                last_activity = now
            elif free_running or now - last_activity > (
                    LOCKSTEP_ARMED_IDLE_S if self.armed_once else LOCKSTEP_IDLE_S):
                # on the stand time moves but the plant does not; armed, commands stopped:
                # the plant flies on (its command timeout then engages the failsafe)
                advance()
                last_activity = now if not self.armed_once else last_activity

    def close(self) -> None:
        s = self.summary
        if s.outcome is None and self.armed_once:
            timed_out = (self._in_failsafe() and (self.faults or self.kill_serve)
                         or self.ground_start)    # a sortie ends landed and disarmed
            s.outcome = (Outcome.TIMEOUT if timed_out else Outcome.COMPLETED).value
        t, r = np.asarray(self._samples_t), np.asarray(self._samples_r)
        if self.ground_start:   # the mission part of a sortie, in time from its start
            t0 = self.mission_start_t
            inside = (np.zeros(len(t), bool) if t0 is None
                      else (t >= t0) & (t < t0 + self.scenario.duration_s - 1e-9))
            t, r = t[inside] - (t0 or 0.0), r[inside]
        if len(t):
            ref = self.scenario.reference(t)[0]
            err = r - ref
            s.rmse_to_reference_m = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))
        s.link_dropped = {r.value: n for r, n in self.link.drop_counts.items() if n}
        if self._log is not None:
            self._log.write(json.dumps({"summary": s.__dict__}) + "\n")
            self._log.close()
            self._log = None
        self.link.close()

    def outcome_record(self) -> dict:
        """`--json OUT`: the outcome from the plant's truth, and what the link showed."""
        s = self.summary
        return {"outcome": s.outcome, "touchdown": s.touchdown,
                "max_tilt_deg_after_fault": s.max_tilt_deg_after_fault,
                "faults": [{"kind": f.kind.value, "at_s": f.at_s, "duration_s": f.duration_s,
                            "value": f.value} for f in self.faults]
                + ([{"kind": KILL, "at_s": self.kill_serve[0]}] if self.kill_serve else []),
                "fault_windows": s.fault_windows,
                "vehicle_modes": s.vehicle_modes, "service_modes": s.service_modes,
                "reaction_ms": s.reaction_ms, "reacted_by": s.reacted_by,
                "vehicle_reaction_ms": s.vehicle_reaction_ms,
                "flight_time_s": s.flight_time_s, "event": s.event,
                "rmse_to_reference_m": s.rmse_to_reference_m, "scenario": self.scenario.name,
                "ground_start": self.ground_start, "mission_start_t_s": self.mission_start_t,
                "touchdowns": [asdict(td) for td in self.plant.touchdowns],
                "max_height_m": self._max_height_m,
                "takeoff_max_height_m": self._takeoff_max_m,
                "dp": self.plant.dp.tolist()}


def install_signal_handlers(vehicle: SimulatedVehicle) -> None:
    signal.signal(signal.SIGTERM, lambda *_: vehicle.stop(signalled=True))
    signal.signal(signal.SIGINT, lambda *_: vehicle.stop(interrupted=True))


def format_summary(s: VehicleSummary) -> str:
    rmse = "-" if s.rmse_to_reference_m is None else f"{s.rmse_to_reference_m:.4f} m"
    td = s.touchdown
    landing = "" if td is None else (
        f"; touchdown at t={td['t_s']:.2f} s: {td['vertical_speed_m_s']:.2f} m/s down, "
        f"{td['horizontal_speed_m_s']:.2f} m/s across, tilt {td['tilt_deg']:.1f} deg")
    return "\n".join([
        f"flightctl sitl: flew {s.flight_time_s:.2f} s, {s.steps} plant steps, "
        f"{s.commands} commands ({s.armed_commands} armed), {s.odometry_sent} odometry sent "
        f"({s.odometry_suppressed} suppressed by faults)",
        f"  outcome: {s.outcome}{landing}",
        f"  RMSE to reference: {rmse}; event: {s.event}; max rotor speed "
        f"{s.max_rotor_speed_rad_s:.1f} rad/s; bad commands {s.bad_commands}; "
        f"catch-up steps {s.catch_up_steps}",
        f"  service heartbeat seen: {s.peer_heartbeat_seen}; link dropped: {s.link_dropped}",
    ])


def _start_service(args, duration: float):
    """`--with-serve`: its configuration checked here first (a bad one is this command's
    error, exit 2), then `flightctl serve` on loopback."""
    from flightctl.service.config import load_service_config

    port = args.connect.rsplit(":", 1)[1]
    device = f"udpin:127.0.0.1:{port}"
    cfg = load_service_config(args.serve_config, **{"scenario": args.scenario,
                                                    "link.device": device,
                                                    "log_path": args.serve_log})
    inputs.output_file(cfg.log_path, "--serve-log")
    cmd = [sys.executable, "-m", "flightctl.cli", "serve", "--config", args.serve_config,
           "--arm", "--scenario", args.scenario, "--device", device]
    if getattr(args, "ground_start", False):
        cmd += ["--sortie"] + (["--duration", str(duration)] if duration else [])
    else:
        cmd += ["--duration", str(duration)]
    if getattr(args, "serve_controller", None):
        cmd += ["--controller", args.serve_controller]
    if args.lockstep:
        cmd += ["--lockstep", "--rate", str(args.control_rate)]
    if args.serve_log:
        cmd += ["--log", args.serve_log]
    if getattr(args, "estimate", False):   # the service knows its estimate source
        cmd += ["--estimate", "--odometry-noise", *map(str, args.noise),
                "--odometry-latency-ms", str(args.latency_ms)]
    for words in args.rerun or ():
        cmd += ["--rerun", *words]
    # the service ends with this vehicle, however it ends (`sitl.lifetime`)
    serve = subprocess.Popen(cmd, preexec_fn=die_with_parent(signal.SIGTERM))
    print(f"flightctl sitl: started serve (pid {serve.pid}): {' '.join(cmd)}", flush=True)
    return serve


def _stop_when_the_service_dies(serve, vehicle: SimulatedVehicle) -> threading.Thread:
    """A watcher: the vehicle stops as soon as the service process fails, or ends before it
    armed the vehicle (nothing would ever arm it: a lockstep vehicle waited on its stand
    for ever); a service that ends cleanly after its --duration leaves the vehicle to
    finish its own."""
    def watch():
        if serve.wait() != 0 or not vehicle.armed_once:
            vehicle.stop()
    thread = threading.Thread(target=watch, name="serve-watch", daemon=True)
    thread.start()
    return thread


def main_from_args(args) -> int:
    """`flightctl sitl` (arguments from `flightctl.cli`)."""
    from pathlib import Path

    from hw_interface.link import parse_udp_device
    from hw_interface.signing import KeyFileError, SigningConfig, TimestampFileError

    try:
        faults = tuple(Fault.parse(f) for f in args.fault)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    kill_at = getattr(args, "kill_serve_at", None)
    if kill_at is not None and not args.with_serve:
        raise ConfigError("--kill-serve-at goes with --with-serve")
    if kill_at is not None and not (math.isfinite(kill_at) and kill_at >= 0):
        raise ConfigError(f"--kill-serve-at: expected a flight time >= 0 (s), got {kill_at}")
    sensors = _sensors_from_args(args)
    try:
        parse_udp_device(args.connect)
    except ValueError as exc:
        raise ConfigError(f"--connect: {exc}") from None
    inputs.output_file(args.log, "--log")
    inputs.output_file(getattr(args, "json", None), "--json")
    scenario = load_scenario(args.scenario)
    inputs.parameter_deviation(args.dp, scenario.vehicle)
    ground_start = getattr(args, "ground_start", False)
    duration = (args.duration if args.duration is not None
                else None if ground_start else scenario.duration_s)
    if getattr(args, "rerun", None) and not args.with_serve:
        raise ConfigError("--rerun on sitl goes with --with-serve: the service logs the "
                          "prediction and tubes")
    signing = None
    if args.signing_key:
        if not args.signing_timestamp:
            raise ConfigError("--signing-key needs --signing-timestamp")
        signing = SigningConfig(Path(args.signing_key), Path(args.signing_timestamp))
    serve = _start_service(args, duration) if args.with_serve else None
    kill = None
    if kill_at is not None:
        def kill_service(pid=serve.pid):
            log.warning("SIGKILL to the service (pid %d)", pid)
            os.kill(pid, signal.SIGKILL)
        kill = (kill_at, kill_service)
    try:
        vehicle = SimulatedVehicle(
            scenario, device=args.connect, dp=args.dp, dp_at_s=args.dp_at,
            odometry_rate_hz=args.rate, control_rate_hz=args.control_rate,
            lockstep=args.lockstep, noise=args.noise, latency_ms=args.latency_ms,
            faults=faults, velocity_frame=args.velocity_frame, log_path=args.log,
            send_arm=args.send_arm, signing=signing, sensors=sensors,
            command_timeout_s=getattr(args, "command_timeout", 0.1), kill_serve=kill,
            seed=getattr(args, "seed", 0), ground_start=ground_start)
    except KeyFileError as exc:
        _end(serve)
        raise ConfigError(f"--signing-key: {exc}") from None
    except TimestampFileError as exc:
        _end(serve)
        raise ConfigError(f"--signing-timestamp: {exc}") from None
    except OSError as exc:
        _end(serve)
        raise ConfigError(f"--connect {args.connect}: {exc.strerror or exc}") from None
    install_signal_handlers(vehicle)
    if serve is not None and kill_at is None:   # a service killed on purpose is the test
        _stop_when_the_service_dies(serve, vehicle)
    try:
        summary = vehicle.run(duration)
    finally:
        if serve is not None:
            if vehicle.signalled:     # stopped from outside: the service goes too, now
                serve.terminate()
            try:
                serve.wait(timeout=2 if summary_landed(vehicle) or vehicle.signalled else 10)
            except subprocess.TimeoutExpired:
                serve.terminate()
                try:
                    serve.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    serve.kill()
                    serve.wait()
    print(format_summary(summary), flush=True)
    if getattr(args, "json", None):
        with open(args.json, "w") as fh:
            json.dump(vehicle.outcome_record(), fh, indent=1)
    if vehicle.interrupted:
        return INTERRUPTED_EXIT
    if serve is not None and not vehicle.armed_once and not vehicle.signalled:
        print(f"flightctl sitl: error: the service exited with code {serve.returncode} before "
              f"it armed the vehicle", file=sys.stderr, flush=True)
        return serve.returncode if serve.returncode and serve.returncode > 0 else 1
    if serve is not None and kill_at is None and serve.returncode != 0:
        print(f"flightctl sitl: error: the service exited with code {serve.returncode} "
              f"after {summary.flight_time_s:.2f} s of flight", file=sys.stderr, flush=True)
        return serve.returncode if serve.returncode > 0 else 1
    if summary.outcome is None:
        return 0 if summary.event is None else 1
    return 0 if summary.outcome in (Outcome.COMPLETED.value, Outcome.LANDED.value) else 1


def summary_landed(vehicle: SimulatedVehicle) -> bool:
    return vehicle.summary.touchdown is not None


def _sensors_from_args(args) -> ImuBaroNoise:
    d = ImuBaroNoise()
    imu_noise = getattr(args, "imu_noise", None) or (math.degrees(d.attitude_noise_rad),
                                                     d.gyro_noise_rad_s)
    imu_bias = getattr(args, "imu_bias", None) or (math.degrees(d.attitude_bias_rad),
                                                   d.gyro_bias_rad_s)
    baro_noise = getattr(args, "baro_noise", None) or (d.height_noise_m, d.climb_noise_m_s)
    baro_bias = getattr(args, "baro_bias", None) or (d.height_bias_m,)
    return ImuBaroNoise(math.radians(imu_noise[0]), math.radians(imu_bias[0]), imu_noise[1],
                        imu_bias[1], baro_noise[0], baro_bias[0], baro_noise[1])


def _end(serve) -> None:
    if serve is not None:
        serve.terminate()
        serve.wait(timeout=10)
