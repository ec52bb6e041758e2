"""`flightctl gcs`: a small scriptable ground station for flying a sortie by hand.

It speaks MAVLink 2 over UDP as system 255 / component 190 (the ground-station
convention) to the service's ground-station endpoint (`link.gcs_device`, e.g. `serve
--gcs udpin:0.0.0.0:14550`), sends a HEARTBEAT every second, prints every STATUSTEXT it
receives, and runs steps in order, each a word with its arguments:

    arm | disarm | kill | takeoff [H] | mission | hold | land
        COMMAND_LONG to the service (MAV_CMD_COMPONENT_ARM_DISARM; `kill` the forced disarm,
        param2 21196, the only one the service takes in flight: the rotors stop; NAV_TAKEOFF
        with param7 = H m above the floor (NaN: the default), MISSION_START,
        NAV_LOITER_UNLIM, NAV_LAND), re-sent up to 3 times until its COMMAND_ACK; a refusal
        ends the script
    setpoint X Y Z YAW_DEG [S]
        SET_POSITION_TARGET_LOCAL_NED (position and yaw; velocity, acceleration and yaw rate
        masked) for the ENU point, streamed at 20 Hz for S s (default 2; when the stream
        stops the service holds there after its timeout)
    waypoints SPEED X1 Y1 Z1 [X2 Y2 Z2 ...]
        TRAJECTORY_REPRESENTATION_WAYPOINTS: up to 5 ENU points flown in order at SPEED m/s
        (0: the service's default), then a hold at the last
    wait PHASE [S]
        until the service's HEARTBEAT custom_mode says PHASE (disarmed, idle, takeoff, hold,
        mission, offboard, land, trajectory), at most S s (default 60)
    sleep S

Positions are given in the controller's ENU frame (x east, y north, z up) and converted to
NED on the wire by `hw_interface.setpoint` (the one place beside `frames`).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

from flightctl.service.commands import FORCE_DISARM
from flightctl.service.phases import Phase
from hw_interface._mavlink import mavlink
from hw_interface.autopilot import statustext_of
from hw_interface.link import MavlinkLink
from hw_interface.setpoint import encode_setpoint, encode_waypoints

M = mavlink
GCS_SYSTEM_ID, GCS_COMPONENT_ID = 255, 190
ACK_TIMEOUT_S = 1.0
COMMAND_TRIES = 3
SETPOINT_RATE_HZ = 20.0
RESULT_NAMES = {v.name.removeprefix("MAV_RESULT_"): k for k, v in
                M.enums["MAV_RESULT"].items() if k != M.MAV_RESULT_ENUM_END}
RESULT_OF = {k: name for name, k in RESULT_NAMES.items()}
COMMANDS = {"arm": (M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0),       # (command, param1, 2)
            "disarm": (M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0),
            "kill": (M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM),
            "takeoff": (M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0), "land": (M.MAV_CMD_NAV_LAND, 0.0, 0.0),
            "mission": (M.MAV_CMD_MISSION_START, 0.0, 0.0),
            "hold": (M.MAV_CMD_NAV_LOITER_UNLIM, 0.0, 0.0)}
PHASE_OF_MODE = {p.custom_mode: p for p in Phase}


class ScriptError(ValueError):
    """A step that cannot be parsed (exit 2)."""


@dataclass
class Step:
    word: str
    args: tuple[float, ...]


def parse_step(text: str) -> Step:
    words = text.split()
    if not words:
        raise ScriptError("empty step")
    word, rest = words[0].lower(), words[1:]
    if word == "wait":
        if not 1 <= len(rest) <= 2 or rest[0] not in {p.value for p in Phase}:
            raise ScriptError(f"step {text!r}: expected 'wait PHASE [S]' with PHASE one of "
                              f"{', '.join(p.value for p in Phase)}")
        return Step(word, (float(Phase(rest[0]).custom_mode),
                           *_numbers(text, rest[1:])))
    counts = {"setpoint": (4, 5), "takeoff": (0, 1), "sleep": (1, 1), "waypoints": (4, 16)}
    lo, hi = counts.get(word, (0, 0))
    if word not in COMMANDS and word not in counts:
        raise ScriptError(f"step {text!r}: unknown (arm, disarm, kill, takeoff [H], mission, "
                          f"hold, land, setpoint X Y Z YAW_DEG [S], waypoints SPEED X Y Z ..., "
                          f"wait PHASE [S], sleep S)")
    if not lo <= len(rest) <= hi or (word == "waypoints" and (len(rest) - 1) % 3):
        raise ScriptError(f"step {text!r}: expected {lo}..{hi} numbers"
                          + (" (SPEED, then X Y Z per point)" if word == "waypoints" else ""))
    return Step(word, _numbers(text, rest))


def _numbers(text: str, words) -> tuple[float, ...]:
    try:
        values = tuple(float(w) for w in words)
    except ValueError:
        raise ScriptError(f"step {text!r}: expected numbers") from None
    if not all(math.isfinite(v) for v in values):
        raise ScriptError(f"step {text!r}: expected finite numbers")
    return values


class GroundStation:
    """The link and the steps; `run` returns the exit status (0 all accepted, 1 not)."""

    def __init__(self, device: str, target_system: int = 1, target_component: int = 191,
                 out=sys.stdout):
        self.link = MavlinkLink(device, system_id=GCS_SYSTEM_ID,
                                component_id=GCS_COMPONENT_ID, peer_system_id=target_system)
        self.target = (target_system, target_component)
        self.out = out
        self.phase: Phase | None = None
        self.acks: list[tuple[int, int]] = []
        self.received: dict[str, int] = {}       # message counts by type (the summary)
        self._hb_last = -math.inf
        self._t0 = time.monotonic()

    def say(self, text: str) -> None:
        print(f"[gcs {time.monotonic() - self._t0:7.2f} s] {text}", file=self.out, flush=True)

    def pump(self) -> None:
        """Heartbeat if due; read what has come (texts, acks, the service's phase)."""
        now = time.monotonic()
        if now - self._hb_last >= 1.0:
            self._hb_last = now
            self.link.send(self.link.mav.heartbeat_encode(
                M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE))
        for msg in self.link.poll(256):
            kind = msg.get_type()
            self.received[kind] = self.received.get(kind, 0) + 1
            if kind == "STATUSTEXT":
                self.say(f"status: {statustext_of(msg)}")
            elif kind == "COMMAND_ACK":
                self.acks.append((msg.command, msg.result))
            elif (kind == "HEARTBEAT" and (msg.get_srcSystem(), msg.get_srcComponent())
                  == self.target):
                phase = PHASE_OF_MODE.get(msg.custom_mode)
                if phase is not self.phase:
                    self.phase = phase
                    self.say(f"phase {phase.value if phase else msg.custom_mode}")

    def _wait(self, seconds: float, until=lambda: False) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.pump()
            if until():
                return True
            time.sleep(0.01)
        return until()

    def command(self, command: int, *params: float) -> int | None:
        """Send until acknowledged; the MAV_RESULT, or None without an ack."""
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(COMMAND_TRIES):
            self.acks.clear()
            self.link.send(self.link.mav.command_long_encode(*self.target, command, 0, *p))
            if self._wait(ACK_TIMEOUT_S, lambda: any(c == command for c, _ in self.acks)):
                return next(r for c, r in self.acks if c == command)
        return None

    def setpoint(self, x: float, y: float, z: float, yaw_deg: float, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.link.send(encode_setpoint(
                self.link.mav, *self.target, int((time.monotonic() - self._t0) * 1e3),
                position_enu_m=(x, y, z), yaw_enu_rad=math.radians(yaw_deg)))
            self._wait(1.0 / SETPOINT_RATE_HZ)

    def step(self, step: Step) -> bool:
        w, a = step.word, step.args
        if w == "sleep":
            self._wait(a[0])
            return True
        if w == "wait":
            phase = PHASE_OF_MODE[int(a[0])]
            ok = self._wait(a[1] if len(a) > 1 else 60.0, lambda: self.phase is phase)
            self.say(f"wait {phase.value}: {'ok' if ok else 'timed out'}")
            return ok
        if w == "waypoints":
            points = [a[i:i + 3] for i in range(1, len(a), 3)]
            self.say(f"waypoints at {a[0]:g} m/s: {points}")
            self.phase = None
            self.link.send(encode_waypoints(self.link.mav,
                                            int((time.monotonic() - self._t0) * 1e6),
                                            points, a[0] or None))
            return True
        if w == "setpoint":
            self.say(f"setpoint {' '.join(f'{v:g}' for v in a)} from monotonic "
                     f"{time.monotonic():.3f}")
            self.phase = None               # unknown until the service's next heartbeat
            self.setpoint(*a[:4], a[4] if len(a) > 4 else 2.0)
            return True
        command, param1, param2 = COMMANDS[w]
        params = [param1, param2] + [0.0] * 4
        if w == "takeoff":
            params.append(a[0] if a else math.nan)
        result = self.command(command, *params)
        name = "no answer" if result is None else RESULT_OF.get(result, str(result))
        self.say(f"{w}{' ' + ' '.join(f'{v:g}' for v in a) if a else ''}: {name}")
        if result == M.MAV_RESULT_ACCEPTED:
            self.phase = None               # unknown until the service's next heartbeat
        return result == M.MAV_RESULT_ACCEPTED

    def run(self, steps: list[Step]) -> int:
        self._wait(0.3)                  # the first heartbeat: the service learns our address
        try:
            for s in steps:
                if not self.step(s):
                    return 1
            return 0
        finally:
            self.say("received " + ", ".join(f"{k} {n}" for k, n in
                                             sorted(self.received.items())))
            self.link.close()


def main_from_args(args) -> int:
    """`flightctl gcs` (arguments from `flightctl.cli`)."""
    from flightctl.config import ConfigError
    from hw_interface.link import parse_udp_device

    try:
        parse_udp_device(args.connect)
    except ValueError as exc:
        raise ConfigError(f"--connect: {exc}") from None
    try:
        steps = [parse_step(s) for s in args.steps]
    except ScriptError as exc:
        raise ConfigError(f"gcs: {exc}") from None
    try:
        gcs = GroundStation(args.connect, args.target_system, args.target_component)
    except OSError as exc:
        raise ConfigError(f"--connect {args.connect}: {exc.strerror or exc}") from None
    return gcs.run(steps)
