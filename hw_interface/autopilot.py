"""What the autopilot streams from its own sensors, and the failsafe's words on the link.

* ATTITUDE_QUATERNION (#61): the autopilot's attitude (q_ned_frd) and body FRD rates from
  its IMU. It keeps coming when the external estimate (ODOMETRY: motion capture, VIO)
  fails, which is what the service's level-and-descend mode flies on.
* VFR_HUD (#74): ``alt`` (m, above mean sea level) and ``climb`` (m/s, up) from the
  autopilot's barometer-aided height estimate. Chosen over ALTITUDE (#141) because the
  regulator needs a climb rate and ALTITUDE carries heights only; LOCAL_POSITION_NED comes
  from the same estimator as ODOMETRY and fails with it. VFR_HUD has no timestamp, so its
  freshness is its arrival time. ``flightctl sitl`` sends height above its ground (z = 0)
  as ``alt`` (a home altitude of 0 m).
* STATUSTEXT (#253) and HEARTBEAT ``system_status``: how either side announces a failsafe.
* MAV_CMD_NAV_LAND from the onboard computer: "I have no attitude: take over and land".

Decoders check one message on their own (finite values, |q| near 1) and return
``Rejected`` otherwise, as :func:`hw_interface.odometry.decode_odometry` does.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from hw_interface import frames
from hw_interface._mavlink import StructMessage, mavlink
from hw_interface.odometry import DEFAULT_QUATERNION_TOLERANCE, Plausibility, Rejected
from hw_interface.reject import RejectReason

__all__ = [
    "AttitudeContinuity",
    "AttitudeQuaternionMessage",
    "ClimbContinuity",
    "AttitudeSample",
    "HeightSample",
    "VfrHudMessage",
    "decode_attitude_quaternion",
    "decode_vfr_hud",
    "encode_attitude_quaternion",
    "encode_statustext",
    "encode_vfr_hud",
    "statustext_of",
]

STATUSTEXT_MAX_CHARS = 50


@dataclass(frozen=True, eq=False)
class AttitudeSample:
    """ATTITUDE_QUATERNION in controller frames."""

    time_s: float                  # time_boot_ms / 1e3
    q_enu_flu: np.ndarray          # (4,), unit
    omega_flu_rad_s: np.ndarray    # (3,)


@dataclass(frozen=True)
class HeightSample:
    """VFR_HUD's height and climb rate (up positive)."""

    height_m: float
    climb_m_s: float


NO_LIMITS = Plausibility()
"""Limits that check nothing (finiteness and |q| are still checked)."""


def encode_attitude_quaternion(mav, time_s: float, q_enu_flu, omega_flu_rad_s):
    q = frames.q_enu_flu_to_q_ned_frd(np.asarray(q_enu_flu, dtype=float))
    w = frames.flu_to_frd(np.asarray(omega_flu_rad_s, dtype=float))
    return mav.attitude_quaternion_encode(int(round(time_s * 1e3)) & 0xFFFFFFFF,
                                          *(float(c) for c in q), *(float(c) for c in w))


def decode_attitude_quaternion(msg, quaternion_tolerance: float = DEFAULT_QUATERNION_TOLERANCE,
                               limits: Plausibility = NO_LIMITS
                               ) -> AttitudeSample | Rejected:
    # checks on Python floats: numpy's per-call cost on 4- and 3-vectors was ~60 us of a
    # message (the service reads 200 a second); the conversions stay those of `frames`
    q = (msg.q1, msg.q2, msg.q3, msg.q4)
    w = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    if not all(map(math.isfinite, q + w)):
        return Rejected(RejectReason.NON_FINITE, f"ATTITUDE_QUATERNION q={list(q)} "
                        f"rates={list(w)}")
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if abs(norm - 1.0) > quaternion_tolerance:
        return Rejected(RejectReason.BAD_QUATERNION, f"ATTITUDE_QUATERNION |q| = {norm:.6g}")
    if max(abs(w[0]), abs(w[1]), abs(w[2])) > limits.angular_rate_max_rad_s:
        return Rejected(RejectReason.IMPLAUSIBLE, f"ATTITUDE_QUATERNION rates={list(w)} "
                        f"beyond {limits.angular_rate_max_rad_s} rad/s")
    return AttitudeSample(msg.time_boot_ms * 1e-3,
                          frames.q_ned_frd_to_q_enu_flu(np.array(q) / norm),
                          frames.frd_to_flu(np.array(w)))


class AttitudeContinuity:
    """One sender's ATTITUDE_QUATERNION stream, judged message by message on arrival: each
    must come later (``time_boot_ms``) than the last one accepted and have turned from it
    by no more than the rate limit allows over that time (plus one millisecond of stamp
    resolution and the attitude noise). On an unsigned link a spoofer sending as the
    vehicle a fixed attitude (the probe: 40 deg of roll, every 2 ms) was flown by the
    level-and-descend regulator into the ground; its packets now fail against the genuine
    stream (its own clock runs backwards, or the attitude jumps). Once the last accepted
    one is older than ``fresh_s`` (local read time) any message starts the stream anew
    (an autopilot's reboot resets ``time_boot_ms``). Messages that do not decode (not
    finite, |q| far from 1) pass here and are refused by `decode_attitude_quaternion`,
    without becoming the reference."""

    def __init__(self, rate_max_rad_s: float, noise_rad: float, fresh_s: float):
        self.rate_max_rad_s = rate_max_rad_s
        self.noise_rad = noise_rad
        self.fresh_s = fresh_s
        self._last: tuple | None = None      # (time_boot_ms, q, read s) of the last accepted

    def accepts(self, msg, read_s: float) -> bool:
        q = (msg.q1, msg.q2, msg.q3, msg.q4)
        norm2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
        if not (math.isfinite(norm2) and norm2 > 0.25):
            return True
        last = self._last
        if last is not None and read_s - last[2] <= self.fresh_s:
            dt_s = (msg.time_boot_ms - last[0]) * 1e-3
            if dt_s <= 0.0:
                return False
            p = last[1]
            cos_half = abs(q[0] * p[0] + q[1] * p[1] + q[2] * p[2] + q[3] * p[3]) / math.sqrt(
                norm2 * (p[0] * p[0] + p[1] * p[1] + p[2] * p[2] + p[3] * p[3]))
            turned_rad = 2.0 * math.acos(min(1.0, cos_half))
            if turned_rad > self.rate_max_rad_s * (dt_s + 1e-3) + self.noise_rad:
                return False
        self._last = (msg.time_boot_ms, q, read_s)
        return True


class ClimbContinuity:
    """One sender's VFR_HUD stream, judged message by message on arrival: the climb rate
    may change from the last one accepted by at most the acceleration limit over the read
    time between them plus ``jitter_s`` (arrival jitter; VFR_HUD carries no stamp), plus
    the velocity noise, and the height by the speed limit likewise plus the position
    noise. A spoofer's "climbing at 3 m/s" as 1/1 made the descent's regulator push the
    vehicle into the ground at 3.4 m/s (docs/results/faults/attitude-spoof-probe). After
    ``fresh_s`` without one any message starts anew. Non-finite ones pass here and are
    refused by `decode_vfr_hud`, without becoming the reference."""

    def __init__(self, limits: Plausibility, fresh_s: float, jitter_s: float):
        self.limits = limits
        self.fresh_s = fresh_s
        self.jitter_s = jitter_s
        self._last: tuple | None = None      # (height, climb, read s) of the last accepted

    def accepts(self, msg, read_s: float) -> bool:
        alt, climb = msg.alt, msg.climb
        if not (math.isfinite(alt) and math.isfinite(climb)):
            return True
        last = self._last
        if last is not None and read_s - last[2] <= self.fresh_s:
            lim = self.limits
            dt_s = read_s - last[2] + self.jitter_s
            if (abs(climb - last[1]) > lim.acceleration_max_m_s2 * dt_s + lim.velocity_noise_m_s
                    or abs(alt - last[0]) > lim.speed_max_m_s * dt_s + lim.position_noise_m):
                return False
        self._last = (alt, climb, read_s)
        return True


class AttitudeQuaternionMessage(StructMessage):
    """ATTITUDE_QUATERNION (#61), see `StructMessage`."""

    __slots__ = ("time_boot_ms", "q1", "q2", "q3", "q4", "rollspeed", "pitchspeed",
                 "yawspeed", "repr_offset_q")
    NAME = "ATTITUDE_QUATERNION"
    id = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
    _PAYLOAD = struct.Struct("<I7f4f")

    @classmethod
    def from_packet(cls, packet: bytes) -> AttitudeQuaternionMessage:
        m, f = cls._unpack(packet)
        (m.time_boot_ms, m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed,
         m.yawspeed) = f[0:8]
        m.repr_offset_q = list(f[8:12])
        return m


class VfrHudMessage(StructMessage):
    """VFR_HUD (#74), see `StructMessage`."""

    __slots__ = ("airspeed", "groundspeed", "alt", "climb", "heading", "throttle")
    NAME = "VFR_HUD"
    id = mavlink.MAVLINK_MSG_ID_VFR_HUD
    _PAYLOAD = struct.Struct("<ffffhH")

    @classmethod
    def from_packet(cls, packet: bytes) -> VfrHudMessage:
        m, f = cls._unpack(packet)
        m.airspeed, m.groundspeed, m.alt, m.climb, m.heading, m.throttle = f
        return m


assert AttitudeQuaternionMessage._PAYLOAD.format == \
    mavlink.MAVLink_attitude_quaternion_message.unpacker.format.replace("Ifffffff", "I7f")
assert VfrHudMessage._PAYLOAD.format == mavlink.MAVLink_vfr_hud_message.unpacker.format


def encode_vfr_hud(mav, height_m: float, climb_m_s: float, heading_deg: int = 0,
                   throttle_pct: int = 0):
    return mav.vfr_hud_encode(0.0, 0.0, int(heading_deg) % 360, int(throttle_pct),
                              float(height_m), float(climb_m_s))


def decode_vfr_hud(msg, limits: Plausibility = NO_LIMITS) -> HeightSample | Rejected:
    """Height (ENU z, m) and climb rate (m/s); finite, with the height inside the flight
    volume's z range and |climb| within the speed limit of `limits`."""
    if not (math.isfinite(msg.alt) and math.isfinite(msg.climb)):
        return Rejected(RejectReason.NON_FINITE, f"VFR_HUD alt={msg.alt} climb={msg.climb}")
    if (not limits.position_min_enu_m[2] <= msg.alt <= limits.position_max_enu_m[2]
            or abs(msg.climb) > limits.speed_max_m_s):
        return Rejected(RejectReason.IMPLAUSIBLE, f"VFR_HUD alt={msg.alt} climb={msg.climb} "
                        "outside the flight volume or speed limit")
    return HeightSample(float(msg.alt), float(msg.climb))


def encode_statustext(mav, text: str, severity: int = mavlink.MAV_SEVERITY_CRITICAL):
    return mav.statustext_encode(severity, text[:STATUSTEXT_MAX_CHARS].encode())


def statustext_of(msg) -> str:
    text = msg.text
    if isinstance(text, bytes | bytearray):
        text = text.decode(errors="replace")
    return text.rstrip("\x00")
