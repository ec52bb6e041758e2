"""SET_POSITION_TARGET_LOCAL_NED <-> the controller's setpoint (ENU), type mask honoured.

The type mask's bits say which fields to IGNORE (MAVLink POSITION_TARGET_TYPEMASK): x, y,
z (1, 2, 4), vx, vy, vz (8, 16, 32), afx, afy, afz (64, 128, 256), FORCE_SET (512:
the acceleration fields are a force; not supported), yaw (1024), yaw_rate (2048). A
vector is used only as a whole: position, velocity and acceleration are each taken when
none of their three bits is set, ignored when all three are, and a partly masked vector is
refused, as is any frame but MAV_FRAME_LOCAL_NED and any used field that is not finite
(an unsigned link may carry NaN or inf; masked fields may hold anything). NED -> ENU goes through
`hw_interface.frames` (the one place that knows both).

TRAJECTORY_REPRESENTATION_WAYPOINTS (a trajectory sent as a whole, MAV_FRAME_LOCAL_NED
by definition): the first `valid_points` (1..5) points, each needing a finite position;
a point's speed is |vel| when its three velocity fields are finite (else the default),
its yaw pos_yaw when finite. Accelerations, yaw rates and per-point commands are not
used (a point with a command other than UINT16_MAX is refused: we would not do it).
"""

from __future__ import annotations

import numpy as np

from flightctl.service.phases import Setpoint, Waypoint
from hw_interface._mavlink import mavlink
from hw_interface.frames import enu_to_ned, ned_to_enu, yaw_enu_to_ned, yaw_ned_to_enu

M = mavlink
POSITION_BITS = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
VELOCITY_BITS = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
ACCELERATION_BITS = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                     | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
                     | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
ALL_BITS = (POSITION_BITS | VELOCITY_BITS | ACCELERATION_BITS
            | M.POSITION_TARGET_TYPEMASK_FORCE_SET | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
            | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


class SetpointRejected(ValueError):
    """A SET_POSITION_TARGET_LOCAL_NED we cannot fly as sent (the message says why)."""


def _vector(mask: int, bits: int, values, name: str) -> np.ndarray | None:
    ignored = mask & bits
    if ignored == bits:
        return None
    if ignored:
        raise SetpointRejected(f"{name} partly masked (type_mask {mask:#06x})")
    vector = np.array(values, dtype=float)
    if not np.all(np.isfinite(vector)):
        raise SetpointRejected(f"{name} not finite: {vector.tolist()}")
    return ned_to_enu(vector)


def _scalar(mask: int, bit: int, value, name: str) -> float | None:
    if mask & bit:
        return None
    value = float(value)
    if not np.isfinite(value):
        raise SetpointRejected(f"{name} not finite: {value}")
    return value


def decode_setpoint(msg) -> Setpoint:
    """The ENU setpoint of one SET_POSITION_TARGET_LOCAL_NED; raises SetpointRejected."""
    if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
        raise SetpointRejected(f"frame {msg.coordinate_frame}: only MAV_FRAME_LOCAL_NED (1)")
    mask = int(msg.type_mask)
    if mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET:
        raise SetpointRejected("force setpoints (FORCE_SET) not supported")
    position = _vector(mask, POSITION_BITS, (msg.x, msg.y, msg.z), "position")
    velocity = _vector(mask, VELOCITY_BITS, (msg.vx, msg.vy, msg.vz), "velocity")
    acceleration = _vector(mask, ACCELERATION_BITS, (msg.afx, msg.afy, msg.afz),
                           "acceleration")
    yaw_ned = _scalar(mask, M.POSITION_TARGET_TYPEMASK_YAW_IGNORE, msg.yaw, "yaw")
    yaw_rate_ned = _scalar(mask, M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, msg.yaw_rate,
                           "yaw_rate")
    yaw = None if yaw_ned is None else yaw_ned_to_enu(yaw_ned)
    yaw_rate = None if yaw_rate_ned is None else -yaw_rate_ned
    if position is None and velocity is None and acceleration is None:
        raise SetpointRejected("no position, velocity or acceleration (type_mask "
                               f"{mask:#06x})")
    return Setpoint(position, velocity, acceleration, yaw, yaw_rate)


def encode_setpoint(mav, target_system: int, target_component: int, time_boot_ms: int, *,
                    position_enu_m=None, velocity_enu_m_s=None, acceleration_enu_m_s2=None,
                    yaw_enu_rad: float | None = None,
                    yaw_rate_enu_rad_s: float | None = None):
    """A SET_POSITION_TARGET_LOCAL_NED from ENU values (None: masked); for ground stations
    and tests."""
    mask = 0
    fields = []
    for value, bits in ((position_enu_m, POSITION_BITS), (velocity_enu_m_s, VELOCITY_BITS),
                        (acceleration_enu_m_s2, ACCELERATION_BITS)):
        if value is None:
            mask |= bits
            fields.append((0.0, 0.0, 0.0))
        else:
            fields.append(tuple(float(v) for v in enu_to_ned(np.asarray(value, float))))
    if yaw_enu_rad is None:
        mask |= M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    if yaw_rate_enu_rad_s is None:
        mask |= M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    yaw = 0.0 if yaw_enu_rad is None else yaw_enu_to_ned(yaw_enu_rad)
    rate = 0.0 if yaw_rate_enu_rad_s is None else -float(yaw_rate_enu_rad_s)
    return mav.set_position_target_local_ned_encode(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component,
        M.MAV_FRAME_LOCAL_NED, mask, *fields[0], *fields[1], *fields[2], yaw, rate)


NO_COMMAND = 0xFFFF


def decode_waypoints(msg) -> list[Waypoint]:
    """The ENU points of one TRAJECTORY_REPRESENTATION_WAYPOINTS; raises SetpointRejected."""
    n = int(msg.valid_points)
    if not 1 <= n <= 5:
        raise SetpointRejected(f"valid_points {n}: expected 1..5")
    points = []
    for k in range(n):
        pos = np.array([msg.pos_x[k], msg.pos_y[k], msg.pos_z[k]], dtype=float)
        if not np.all(np.isfinite(pos)):
            raise SetpointRejected(f"point {k}: position not finite")
        if msg.command[k] != NO_COMMAND:
            raise SetpointRejected(f"point {k}: command {msg.command[k]} not supported")
        vel = np.array([msg.vel_x[k], msg.vel_y[k], msg.vel_z[k]], dtype=float)
        speed = float(np.linalg.norm(vel)) if np.all(np.isfinite(vel)) else None
        yaw = float(msg.pos_yaw[k])
        points.append(Waypoint(ned_to_enu(pos), speed,
                               yaw_ned_to_enu(yaw) if np.isfinite(yaw) else None))
    return points


def encode_waypoints(mav, time_usec: int, positions_enu_m, speed_m_s: float | None = None):
    """A TRAJECTORY_REPRESENTATION_WAYPOINTS through ENU points (1..5) at one speed
    (None: the receiver's default), yaw held; for ground stations and tests."""
    nan = float("nan")
    pts = [enu_to_ned(np.asarray(p, float)) for p in positions_enu_m]
    n = len(pts)
    pad = [nan] * (5 - n)
    cols = [[float(p[i]) for p in pts] + pad for i in range(3)]
    vel = [[nan] * 5 for _ in range(3)]
    if speed_m_s is not None:     # the speed rides on vx (the receiver takes |vel|)
        vel = [[float(speed_m_s)] * n + pad, [0.0] * n + pad, [0.0] * n + pad]
    return mav.trajectory_representation_waypoints_encode(
        int(time_usec), n, *cols, *vel, *([[nan] * 5] * 3), [nan] * 5, [nan] * 5,
        [NO_COMMAND] * 5)
