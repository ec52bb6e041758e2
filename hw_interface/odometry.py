"""ODOMETRY (#331) <-> controller state estimate.

The controller state is ``x = (r_enu [m], v_enu [m/s], q_enu_flu, omega_flu [rad/s])``,
shape ``(13,)``, with ``q_enu_flu = (qw, qx, qy, qz)`` rotating body FLU into
world ENU. MAVLink ODOMETRY carries position in ``frame_id`` (we accept only
MAV_FRAME_LOCAL_NED), the attitude ``q_ned_frd``, velocity in ``child_frame_id``
(MAV_FRAME_BODY_FRD or MAV_FRAME_LOCAL_NED) and body FRD angular rates.

:func:`decode_odometry` checks one message on its own; :class:`OdometryFilter`
adds the sender, the physical plausibility (:class:`Plausibility`) and the checks
that need history (estimator resets, time order, time jumps) and is what the
service should use.
"""

import math
import struct
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hw_interface import frames
from hw_interface._mavlink import StructMessage, mavlink
from hw_interface.reject import RejectReason

__all__ = [
    "DEFAULT_QUATERNION_TOLERANCE",
    "OdometryFilter",
    "OdometryMessage",
    "Plausibility",
    "RejectReason",
    "Rejected",
    "StateEstimate",
    "decode_odometry",
    "encode_odometry",
]

_SQRT_HALF = math.sqrt(0.5)

DEFAULT_QUATERNION_TOLERANCE = 1e-2
"""Maximum accepted | |q| - 1 |. ODOMETRY floats are float32, so a correct
sender's norm error is ~1e-7; 1e-2 only catches corrupted or garbage attitudes."""

STATE_DIM = 13

_ODOMETRY_REASONS = (
    RejectReason.WRONG_FRAME,
    RejectReason.NON_FINITE,
    RejectReason.BAD_QUATERNION,
    RejectReason.IMPLAUSIBLE,
    RejectReason.TIME_BACKWARDS,
    RejectReason.TIME_JUMP,
    RejectReason.RESET_UNCONFIRMED,
    RejectReason.WRONG_SYSTEM,
)

REANCHOR_SPAN_S = 0.5
"""A stream rejected only for its time (backwards or jumping ahead) that is consistent in
itself for this long (local time) becomes the new time base: a vehicle whose estimator
restarted without counting a reset, or a real stream after one spoofed far-future stamp
that arrived before any genuine one, is not locked out for good."""
REANCHOR_MIN_MESSAGES = 5

RESET_CONFIRM_S = 0.035
"""An estimator reset (a new reset_counter) becomes the new time base once its stream has
run for this long (local read time, at least RESET_MIN_MESSAGES messages, time increasing)
with no message of the current counter accepted meanwhile. A genuine reset ends the old
counter's stream; a spoofer's packets with another counter, on an unsigned link, are
interleaved with the genuine stream, which keeps clearing them. Accepted at once, 100
spoofed resets in 1 s crashed a two-process SITL flight within 0.7 s (each flipped the
estimate and re-initialised the controller: docs/results/faults/reset-flood-probe).
The span must exceed the gaps between genuine messages as the service reads them (one per
cycle: 20 ms at 50 Hz, so odometry at >= 30 Hz is protected, slower is not; signing
protects any rate) and stay below the failsafe's stale_after_s (0.05 s) less a cycle, so
that a genuine reset is taken before the old estimate goes stale (at 50 Hz in the third
cycle of the new stream, 40 ms after its first message)."""
RESET_MIN_MESSAGES = 3

_VELOCITY_FRAMES = {
    "body": mavlink.MAV_FRAME_BODY_FRD,
    "local": mavlink.MAV_FRAME_LOCAL_NED,
}


# eq=False: field-wise == on an ndarray is ambiguous; compare .x explicitly.
@dataclass(frozen=True, eq=False)
class StateEstimate:
    """A validated state estimate in controller frames.

    Attributes
    ----------
    time_s : float
        Vehicle estimator time (ODOMETRY ``time_usec`` / 1e6) [s].
    x : numpy.ndarray, shape (13,)
        ``(r_enu [m], v_enu [m/s], q_enu_flu (qw, qx, qy, qz), omega_flu [rad/s])``,
        unit quaternion; read-only.
    reset_counter : int
        Estimator reset counter from the message.
    new_time_base : bool
        The first estimate of a new time base (an estimator reset, or a re-anchored
        stream, see :class:`OdometryFilter`): the state may have jumped, so a controller
        should be re-initialised at it.
    values : list of float
        x as 13 Python floats (the same numbers), made with it: the gate and the tracker
        compare them without converting the array back (a plain attribute, not a
        property: it is read several times a cycle).
    """

    time_s: float
    x: np.ndarray
    reset_counter: int
    new_time_base: bool = False
    values: list[float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        x = np.array(self.x, dtype=float)
        if x.shape != (STATE_DIM,):
            raise ValueError(f"x must have shape ({STATE_DIM},), got {x.shape}")
        # frozen only stops attribute assignment; also freeze the buffer.
        x.setflags(write=False)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "values", x.tolist())

    @classmethod
    def _of_values(cls, time_s: float, values: list[float], reset_counter: int,
                   new_time_base: bool = False) -> "StateEstimate":
        """The estimate of 13 Python floats, keeping them (`values`) beside the array: the
        gate and the tracker compare them without converting the array back each time
        (the array is built here, so the copy of `__post_init__` is not needed)."""
        est = cls.__new__(cls)
        x = np.array(values, dtype=float)
        x.setflags(write=False)
        set_ = object.__setattr__
        set_(est, "time_s", time_s)
        set_(est, "x", x)
        set_(est, "reset_counter", reset_counter)
        set_(est, "new_time_base", new_time_base)
        set_(est, "values", values)
        return est


@dataclass(frozen=True)
class Rejected:
    """A message that must not reach the controller, and why."""

    reason: RejectReason
    detail: str


_PAYLOAD = struct.Struct("<Q3f4f3f3f21f21fBBBBb")
assert _PAYLOAD.format == mavlink.MAVLink_odometry_message.unpacker.format.replace(
    "fff4fffffff", "3f4f3f3f")


_RESET_COUNTER_OFFSET = struct.calcsize("<Q3f4f3f3f21f21fBB")   # in the payload


def packet_reset_counter(packet: bytes) -> int:
    """The ``reset_counter`` of a checked MAVLink 2 ODOMETRY packet, read from its bytes
    (0 where MAVLink 2 dropped it as a trailing zero)."""
    offset = mavlink.HEADER_LEN_V2 + _RESET_COUNTER_OFFSET
    return packet[offset] if packet[1] > _RESET_COUNTER_OFFSET else 0


class OdometryMessage(StructMessage):
    """An ODOMETRY decoded straight from a checked packet's payload (see
    `hw_interface._mavlink.StructMessage`): the fields of pymavlink's
    MAVLink_odometry_message that the gate and the loop use."""

    __slots__ = ("time_usec", "x", "y", "z", "q", "vx", "vy", "vz", "rollspeed",
                 "pitchspeed", "yawspeed", "frame_id", "child_frame_id", "reset_counter",
                 "estimator_type", "quality")
    NAME = "ODOMETRY"
    id = mavlink.MAVLINK_MSG_ID_ODOMETRY
    _PAYLOAD = _PAYLOAD

    @classmethod
    def from_packet(cls, packet: bytes) -> "OdometryMessage":
        m, f = cls._unpack(packet)
        (m.time_usec, m.x, m.y, m.z) = f[0:4]
        m.q = f[4:8]
        (m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed, m.yawspeed) = f[8:14]
        (m.frame_id, m.child_frame_id, m.reset_counter, m.estimator_type,
         m.quality) = f[56:61]
        return m


def _require_odometry(msg: mavlink.MAVLink_message) -> None:
    if msg.get_type() != "ODOMETRY":
        raise TypeError(f"expected an ODOMETRY message, got {msg.get_type()}")


def decode_odometry(
    msg: mavlink.MAVLink_odometry_message,
    quaternion_tolerance: float = DEFAULT_QUATERNION_TOLERANCE,
) -> StateEstimate | Rejected:
    """Convert one ODOMETRY message to a :class:`StateEstimate`, or reject it.

    Only checks that need no history: frames, finiteness and quaternion norm.
    A quaternion within tolerance is renormalised.

    Parameters
    ----------
    msg : MAVLink_odometry_message
    quaternion_tolerance : float
        Maximum accepted | |q| - 1 |.

    Returns
    -------
    StateEstimate or Rejected
        Rejected with WRONG_FRAME, NON_FINITE or BAD_QUATERNION.

    Raises
    ------
    TypeError
        If ``msg`` is not an ODOMETRY message (a programming error, not bad data).
    """
    _require_odometry(msg)
    if msg.frame_id != mavlink.MAV_FRAME_LOCAL_NED or msg.child_frame_id not in (
        mavlink.MAV_FRAME_BODY_FRD,
        mavlink.MAV_FRAME_LOCAL_NED,
    ):
        return Rejected(
            RejectReason.WRONG_FRAME,
            f"frame_id={msg.frame_id} child_frame_id={msg.child_frame_id}; expected "
            f"frame_id=MAV_FRAME_LOCAL_NED and child_frame_id MAV_FRAME_BODY_FRD or LOCAL_NED",
        )

    # Scalar arithmetic on the message's floats: one small array at the end instead of
    # the general (stacked) routines of `frames`, which cost ten times more per message.
    # The conversions are those of `frames` (tests/test_hw_odometry.py compares them).
    x_n, y_n, z_n = msg.x, msg.y, msg.z
    qw, qx, qy, qz = msg.q
    vx, vy, vz = msg.vx, msg.vy, msg.vz
    p, q_rate, r = msg.rollspeed, msg.pitchspeed, msg.yawspeed
    if not all(map(math.isfinite, (x_n, y_n, z_n, qw, qx, qy, qz, vx, vy, vz, p, q_rate, r))):
        values = [x_n, y_n, z_n, qw, qx, qy, qz, vx, vy, vz, p, q_rate, r]
        return Rejected(RejectReason.NON_FINITE, f"non-finite field in {values}")

    q_norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if abs(q_norm - 1.0) > quaternion_tolerance:
        return Rejected(
            RejectReason.BAD_QUATERNION,
            f"|q| = {q_norm:.6g}, tolerance {quaternion_tolerance:g}",
        )
    qw, qx, qy, qz = qw / q_norm, qx / q_norm, qy / q_norm, qz / q_norm

    if msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:   # v_ned = R(q_ned_frd) v_frd
        vx, vy, vz = (
            (1 - 2 * (qy * qy + qz * qz)) * vx + 2 * (qx * qy - qw * qz) * vy
            + 2 * (qx * qz + qw * qy) * vz,
            2 * (qx * qy + qw * qz) * vx + (1 - 2 * (qx * qx + qz * qz)) * vy
            + 2 * (qy * qz - qw * qx) * vz,
            2 * (qx * qz - qw * qy) * vx + 2 * (qy * qz + qw * qx) * vy
            + (1 - 2 * (qx * qx + qy * qy)) * vz,
        )
    # NED -> ENU: (n, e, d) -> (e, n, -d); q_enu_flu = q_enu_ned (x) q_ned_frd (x) q_frd_flu
    # with q_enu_ned = (0, s, s, 0), q_frd_flu = (0, 1, 0, 0); FRD -> FLU: (x, -y, -z)
    s2 = _SQRT_HALF
    values = [y_n, x_n, -z_n, vy, vx, -vz,
              -s2 * (qw + qz), -s2 * (qx + qy), s2 * (qy - qx), -s2 * (qw - qz),
              p, -q_rate, -r]
    return StateEstimate._of_values(msg.time_usec * 1e-6, values, msg.reset_counter)


@dataclass(frozen=True)
class Plausibility:
    """Physical limits of an estimate (controller frames); infinite limits check nothing.

    Parameters
    ----------
    position_min_enu_m, position_max_enu_m : tuple of 3 float
        Flight volume, margin included [m].
    speed_max_m_s : float
        Largest |v| [m/s].
    angular_rate_max_rad_s : float
        Largest |omega| per body axis [rad/s].
    time_jump_tolerance_s : float
        ``time_usec`` may run ahead of the local clock by at most this much more than any
        accepted message did [s] (see :class:`OdometryFilter`).
    acceleration_max_m_s2, angular_acceleration_max_rad_s2 : float
        Largest |dv/dt| and per-axis |domega/dt| between two estimates of one time base;
        `gyroscopic_factor` x |omega|^2 (of the earlier one) joins the latter.
    position_noise_m, velocity_noise_m_s, attitude_noise_rad, angular_rate_noise_rad_s
        What two estimates may differ by beyond the limits x the time between them (their
        noise, one estimator correction).
    """

    position_min_enu_m: tuple[float, float, float] = (-math.inf,) * 3
    position_max_enu_m: tuple[float, float, float] = (math.inf,) * 3
    speed_max_m_s: float = math.inf
    angular_rate_max_rad_s: float = math.inf
    time_jump_tolerance_s: float = math.inf
    acceleration_max_m_s2: float = math.inf
    angular_acceleration_max_rad_s2: float = math.inf
    gyroscopic_factor: float = 0.0
    position_noise_m: float = 0.0
    velocity_noise_m_s: float = 0.0
    attitude_noise_rad: float = 0.0
    angular_rate_noise_rad_s: float = 0.0

    def violation(self, x) -> str | None:
        """Why the state `x` (13 floats: the gate passes `StateEstimate.values`) is
        implausible, or None."""
        # on Python floats: numpy's per-call cost on 3-vectors was most of the gate's
        r0, r1, r2, v0, v1, v2, *_, w0, w1, w2 = x
        lo, hi = self.position_min_enu_m, self.position_max_enu_m
        if not (lo[0] <= r0 <= hi[0] and lo[1] <= r1 <= hi[1] and lo[2] <= r2 <= hi[2]):
            return (f"position {[r0, r1, r2]} m outside the flight volume "
                    f"{list(lo)}..{list(hi)}")
        speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if speed > self.speed_max_m_s:
            return f"speed {speed:.4g} m/s > {self.speed_max_m_s:g}"
        rate = max(abs(w0), abs(w1), abs(w2))
        if rate > self.angular_rate_max_rad_s:
            return f"angular rate {rate:.4g} rad/s > {self.angular_rate_max_rad_s:g}"
        return None

    def step_violation(self, x_prev, x, dt_s: float) -> str | None:
        """Why `x` cannot follow `x_prev` (both 13 floats, one time base) `dt_s` later, or
        None: each part may change by at most its rate limit x dt_s plus its noise."""
        a, b = x_prev, x
        d = [bi - ai for ai, bi in zip(a, b, strict=True)]
        moved = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if moved > self.speed_max_m_s * dt_s + self.position_noise_m:
            return f"moved {moved:.4g} m in {dt_s:.4g} s at most {self.speed_max_m_s:g} m/s"
        dv = math.sqrt(d[3] * d[3] + d[4] * d[4] + d[5] * d[5])
        if dv > self.acceleration_max_m_s2 * dt_s + self.velocity_noise_m_s:
            return (f"velocity changed {dv:.4g} m/s in {dt_s:.4g} s, at most "
                    f"{self.acceleration_max_m_s2:.4g} m/s^2")
        alpha = (self.angular_acceleration_max_rad_s2
                 + self.gyroscopic_factor * (a[10] * a[10] + a[11] * a[11] + a[12] * a[12]))
        dw = max(abs(d[10]), abs(d[11]), abs(d[12]))
        if dw > alpha * dt_s + self.angular_rate_noise_rad_s:
            return (f"angular rate changed {dw:.4g} rad/s in {dt_s:.4g} s, at most "
                    f"{alpha:.4g} rad/s^2")
        dot = abs(a[6] * b[6] + a[7] * b[7] + a[8] * b[8] + a[9] * b[9])
        turned = 2.0 * math.acos(min(1.0, dot))
        if turned > self.angular_rate_max_rad_s * dt_s + self.attitude_noise_rad:
            return (f"attitude turned {turned:.4g} rad in {dt_s:.4g} s, at most "
                    f"{self.angular_rate_max_rad_s:g} rad/s")
        return None


_UNCHECKED = object()
"""`OdometryFilter.precheck`: the step check was not made (it did not apply then)."""


@dataclass
class OdometryFilter:
    """Stateful ODOMETRY gate: nothing rejected ever reaches the controller, and nothing
    rejected moves any reference (time, reset counter) of the gate.

    Order of the checks, each on what passed the previous ones:

    1. the sender must be ``vehicle_system_id`` (WRONG_SYSTEM);
    2. :func:`decode_odometry` (WRONG_FRAME, NON_FINITE, BAD_QUATERNION);
    3. ``plausibility``: within the flight volume, speed and rate limits (IMPLAUSIBLE);
    4. a change of ``reset_counter`` is an estimator reset: recognised *before* the time
       checks, it becomes the new time base (``new_time_base``) whatever its time, once
       its stream is confirmed (``RESET_CONFIRM_S``; until then RESET_UNCONFIRMED; at
       once when the caller passes no local time);
    5. ``time_usec`` must strictly increase over the last accepted message
       (TIME_BACKWARDS) and, when the caller passes the local time, may not run ahead of
       the local clock by more than the most any accepted message did, plus a tolerance
       (TIME_JUMP). "The most any did" (max of time_usec - local read time) is the
       offset of the least delayed message, so a genuine message, however late the
       previous ones were read, is within it; a forged far-future stamp is not; and
       the change since the last accepted one must be physical
       (``Plausibility.step_violation``, IMPLAUSIBLE);
    6. a stream rejected only by 5. but consistent in itself for ``REANCHOR_SPAN_S`` of
       local time becomes the new time base (``new_time_base``), so no stamp, however
       far in the future, can lock the vehicle out for good.

    Parameters
    ----------
    vehicle_system_id : int
        MAVLink system id of the vehicle whose estimator we trust.
    quaternion_tolerance : float
        See :func:`decode_odometry`.
    plausibility : Plausibility
        Physical limits; none by default.
    """

    vehicle_system_id: int
    quaternion_tolerance: float = DEFAULT_QUATERNION_TOLERANCE
    plausibility: Plausibility = field(default_factory=Plausibility)
    accepted_count: int = field(default=0, init=False)
    new_time_bases: int = field(default=0, init=False)
    prechecks_used: int = field(default=0, init=False)   # messages `process` found prechecked
    # accepted messages of the current counter that cleared a new counter's stream being
    # confirmed: two streams with the vehicle's id interleave (a spoofer, or a second
    # estimator), and which one is genuine cannot be told from the link
    interleaved_resets: int = field(default=0, init=False)
    _reject_counts: dict[RejectReason, int] = field(init=False, repr=False)
    _last_time_usec: int | None = field(default=None, init=False, repr=False)
    _max_offset_s: float | None = field(default=None, init=False, repr=False)
    _reset_counter: int | None = field(default=None, init=False, repr=False)
    _last_x: list[float] | None = field(default=None, init=False, repr=False)
    # the time-rejected stream that may become the new time base: (first local s,
    # last time_usec, last local s, messages)
    _candidate: tuple[float, int, float, int] | None = field(default=None, init=False,
                                                            repr=False)
    # the new reset counter's stream being confirmed: (counter, first local s, last
    # time_usec, messages)
    _reset_candidate: tuple[int, float, int, int] | None = field(default=None, init=False,
                                                                 repr=False)
    # `precheck`: (the message, the accepted count then, its static result, its step check)
    _pre: tuple | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if not 1 <= self.vehicle_system_id <= 255:
            raise ValueError(f"vehicle_system_id must be in 1..255, got {self.vehicle_system_id}")
        if not self.quaternion_tolerance > 0:
            raise ValueError(f"quaternion_tolerance must be > 0, got {self.quaternion_tolerance}")
        self._reject_counts = dict.fromkeys(_ODOMETRY_REASONS, 0)

    @property
    def reject_counts(self) -> dict[RejectReason, int]:
        """Number of rejected messages per reason (a copy)."""
        return dict(self._reject_counts)

    @property
    def last_accepted_time_s(self) -> float | None:
        """Estimator time of the last accepted message [s], None before the first."""
        return None if self._last_time_usec is None else self._last_time_usec * 1e-6

    def process(self, msg: mavlink.MAVLink_odometry_message,
                now_s: float | None = None) -> StateEstimate | Rejected:
        """Validate one received ODOMETRY message.

        Parameters
        ----------
        msg : MAVLink_odometry_message
            As returned by :meth:`hw_interface.link.MavlinkLink.poll`.
        now_s : float, optional
            Local monotonic time the message was read [s]; without it there is no
            TIME_JUMP check and no re-anchoring.

        Returns
        -------
        StateEstimate or Rejected
        """
        result = self._check(msg, now_s)
        if isinstance(result, Rejected):
            self._reject_counts[result.reason] += 1
        else:
            self.accepted_count += 1
            self.new_time_bases += int(result.new_time_base)
        return result

    def _accept(self, msg, decoded: StateEstimate, now_s: float | None,
                new_time_base: bool) -> StateEstimate:
        self._reset_counter = msg.reset_counter
        self._last_time_usec = msg.time_usec
        self._last_x = decoded.values
        if now_s is not None:
            offset_s = msg.time_usec * 1e-6 - now_s
            self._max_offset_s = (offset_s if new_time_base or self._max_offset_s is None
                                  else max(self._max_offset_s, offset_s))
        if self._reset_candidate is not None and not new_time_base:
            self.interleaved_resets += 1
        self._candidate = self._reset_candidate = None
        if new_time_base:
            return StateEstimate._of_values(decoded.time_s, decoded.values,
                                            decoded.reset_counter, True)
        return decoded

    def precheck(self, msg) -> None:
        """Ahead of :meth:`process` (the service's slack before a cycle, on the message the
        link decoded early): the checks that need no local time, which are functions of
        the message and of the last accepted estimate only (the sender, the decode, the
        plausibility, the step from the last accepted estimate). `process` uses them if
        it is handed this very message while the gate accepted nothing since; otherwise it
        checks from scratch. Counts nothing, moves nothing: the outcome of `process`, and
        the gate's state after it, are the same with or without a precheck."""
        _require_odometry(msg)
        static = self._static(msg)
        step = _UNCHECKED
        last = self._last_time_usec
        if (static.__class__ is not Rejected and last is not None
                and msg.reset_counter == self._reset_counter and msg.time_usec > last):
            step = self.plausibility.step_violation(self._last_x, static.values,
                                                    (msg.time_usec - last) * 1e-6)
        self._pre = (msg, self.accepted_count, static, step, self.plausibility,
                     self.quaternion_tolerance)

    def _static(self, msg) -> StateEstimate | Rejected:
        """The checks of one message on its own: the sender, the decode, the plausibility."""
        if msg.get_srcSystem() != self.vehicle_system_id:
            return Rejected(
                RejectReason.WRONG_SYSTEM,
                f"from system {msg.get_srcSystem()}, vehicle is {self.vehicle_system_id}",
            )
        decoded = decode_odometry(msg, self.quaternion_tolerance)
        if decoded.__class__ is Rejected:
            return decoded
        why = self.plausibility.violation(decoded.values)
        if why is not None:
            return Rejected(RejectReason.IMPLAUSIBLE, why)
        return decoded

    def _check(self, msg, now_s: float | None) -> StateEstimate | Rejected:
        if msg.__class__ is not OdometryMessage:   # the link's own decode is one
            _require_odometry(msg)
        pre, self._pre = self._pre, None
        if (pre is not None and pre[0] is msg and pre[1] == self.accepted_count
                and pre[4] is self.plausibility and pre[5] == self.quaternion_tolerance):
            decoded, step = pre[2], pre[3]     # `precheck` of this message, gate unchanged
            self.prechecks_used += 1
        else:
            decoded, step = self._static(msg), _UNCHECKED
        if decoded.__class__ is Rejected:
            return decoded
        if self._last_time_usec is None:
            return self._accept(msg, decoded, now_s, False)
        if msg.reset_counter != self._reset_counter:
            if self._confirms_reset(msg.reset_counter, msg.time_usec, now_s):
                return self._accept(msg, decoded, now_s, True)
            return Rejected(RejectReason.RESET_UNCONFIRMED,
                            f"reset_counter {msg.reset_counter} (accepted "
                            f"{self._reset_counter}): not yet {RESET_CONFIRM_S:g} s alone")
        rejected = self._time_rejection(msg.time_usec, now_s)
        if rejected is None:
            why = step if step is not _UNCHECKED else self.plausibility.step_violation(
                self._last_x, decoded.values, (msg.time_usec - self._last_time_usec) * 1e-6)
            if why is not None:
                return Rejected(RejectReason.IMPLAUSIBLE, why)
            return self._accept(msg, decoded, now_s, False)
        if self._reanchors(msg.time_usec, now_s):
            return self._accept(msg, decoded, now_s, True)
        return rejected

    def _time_rejection(self, time_usec: int, now_s: float | None) -> Rejected | None:
        last = self._last_time_usec
        if time_usec <= last:
            return Rejected(RejectReason.TIME_BACKWARDS,
                            f"time_usec {time_usec} <= last accepted {last}")
        if now_s is None or self._max_offset_s is None:
            return None
        ahead_s = time_usec * 1e-6 - now_s - self._max_offset_s
        if ahead_s > self.plausibility.time_jump_tolerance_s:
            return Rejected(RejectReason.TIME_JUMP,
                            f"time_usec {time_usec} is {ahead_s:.6g} s further ahead of the "
                            f"local clock than any accepted estimate, "
                            f"{self.plausibility.time_jump_tolerance_s:g} s allowed")
        return None

    def _confirms_reset(self, counter: int, time_usec: int, now_s: float | None) -> bool:
        """Count a message of a new reset counter into its stream; whether that stream has
        now run alone for RESET_CONFIRM_S (an accepted message clears it, `_accept`)."""
        if now_s is None:
            return True
        c = self._reset_candidate
        if c is None or c[0] != counter or time_usec <= c[2]:
            self._reset_candidate = (counter, now_s, time_usec, 1)
            return False
        self._reset_candidate = (counter, c[1], time_usec, c[3] + 1)
        return now_s - c[1] >= RESET_CONFIRM_S and c[3] + 1 >= RESET_MIN_MESSAGES

    def _reanchors(self, time_usec: int, now_s: float | None) -> bool:
        """Count a time-rejected message into the candidate stream; whether that stream
        is now long and consistent enough to become the new time base."""
        if now_s is None:
            return False
        c = self._candidate
        tolerance_s = min(self.plausibility.time_jump_tolerance_s, REANCHOR_SPAN_S)
        if (c is None or time_usec <= c[1]
                or (time_usec - c[1]) * 1e-6 > now_s - c[2] + tolerance_s):
            self._candidate = (now_s, time_usec, now_s, 1)
            return False
        self._candidate = (c[0], time_usec, now_s, c[3] + 1)
        return now_s - c[0] >= REANCHOR_SPAN_S and c[3] + 1 >= REANCHOR_MIN_MESSAGES


def encode_odometry(
    mav: mavlink.MAVLink,
    time_s: float,
    x: np.ndarray,
    velocity_frame: Literal["body", "local"] = "body",
    reset_counter: int = 0,
) -> mavlink.MAVLink_odometry_message:
    """Build an ODOMETRY message from a controller-frame state (vehicle/SITL side).

    Parameters
    ----------
    mav : pymavlink MAVLink
        Protocol object of the sending link (``MavlinkLink.mav``).
    time_s : float
        Estimator time [s], sent as ``time_usec``.
    x : array_like, shape (13,)
        ``(r_enu, v_enu, q_enu_flu, omega_flu)``; the quaternion is renormalised.
    velocity_frame : {"body", "local"}
        Send velocity in body FRD (child_frame_id MAV_FRAME_BODY_FRD, what PX4
        sends) or in local NED (child_frame_id MAV_FRAME_LOCAL_NED).
    reset_counter : int
        Estimator reset counter, 0..255.

    Returns
    -------
    MAVLink_odometry_message
        Covariances are marked unknown (NaN first element, per the spec).

    Raises
    ------
    ValueError
        On a wrong shape, non-finite value, zero quaternion, negative time,
        unknown ``velocity_frame`` or out-of-range ``reset_counter``.
    """
    state = np.asarray(x, dtype=float)
    if state.shape != (STATE_DIM,):
        raise ValueError(f"x must have shape ({STATE_DIM},), got {state.shape}")
    if not np.all(np.isfinite(state)):
        raise ValueError(f"x must be finite, got {state.tolist()}")
    if not (np.isfinite(time_s) and time_s >= 0):
        raise ValueError(f"time_s must be finite and >= 0, got {time_s}")
    if velocity_frame not in _VELOCITY_FRAMES:
        raise ValueError(f"velocity_frame must be 'body' or 'local', got {velocity_frame!r}")
    if not 0 <= reset_counter <= 255:
        raise ValueError(f"reset_counter must be in 0..255, got {reset_counter}")

    pos_enu_m, vel_enu_m_s = state[0:3], state[3:6]
    q_enu_flu, omega_flu_rad_s = state[6:10], state[10:13]
    q_norm = np.linalg.norm(q_enu_flu)
    if q_norm < 1e-6:
        raise ValueError("q_enu_flu must be non-zero")
    q_enu_flu = q_enu_flu / q_norm

    if velocity_frame == "body":
        vel_flu_m_s = frames.quat_rotate(frames.quat_conjugate(q_enu_flu), vel_enu_m_s)
        vel_child_m_s = frames.flu_to_frd(vel_flu_m_s)
    else:
        vel_child_m_s = frames.enu_to_ned(vel_enu_m_s)
    pos_ned_m = frames.enu_to_ned(pos_enu_m)
    q_ned_frd = frames.q_enu_flu_to_q_ned_frd(q_enu_flu)
    omega_frd_rad_s = frames.flu_to_frd(omega_flu_rad_s)
    unknown_covariance = [float("nan")] + [0.0] * 20

    return mav.odometry_encode(
        time_usec=int(round(time_s * 1e6)),
        frame_id=mavlink.MAV_FRAME_LOCAL_NED,
        child_frame_id=_VELOCITY_FRAMES[velocity_frame],
        x=pos_ned_m[0],
        y=pos_ned_m[1],
        z=pos_ned_m[2],
        q=q_ned_frd.tolist(),
        vx=vel_child_m_s[0],
        vy=vel_child_m_s[1],
        vz=vel_child_m_s[2],
        rollspeed=omega_frd_rad_s[0],
        pitchspeed=omega_frd_rad_s[1],
        yawspeed=omega_frd_rad_s[2],
        pose_covariance=unknown_covariance,
        velocity_covariance=unknown_covariance,
        reset_counter=reset_counter,
        estimator_type=mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN,
    )
