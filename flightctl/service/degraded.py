"""Level and descend: the closed-loop regulator both sides fly when the estimate is lost.

An LQ regulator of the nominal model linearised at hover, on the part of the state that
does not need a position fix: velocity in the heading frame (world ENU turned by -yaw),
the tilt (vector part of the tilt quaternion, x and y), the body rates, and the horizontal
displacement since the regulator took over (integral of the velocity)::

    z = (v_x, v_y, v_z, q_tilt_x, q_tilt_y, omega_x, omega_y, omega_z, d_x, d_y)   (10,)
    u = u_eq - K (z - z_ref),   z_ref = (0, 0, climb_ref, 0, ..., 0)

Yaw itself is not regulated (only its rate): a vehicle coming down does not need a
heading. The attitude q = q_yaw (x) q_tilt is split so that the gains, designed at yaw 0,
hold at any heading. K is the discrete LQR gain of the model discretised (zero-order hold)
at the period it runs at (5 ms on the vehicle, the loop period in the service). The
displacement term is what takes up a CoM offset the nominal model does not know: a
velocity-only loop balances the offset's torque with a standing drift (about 0.5 m/s for
2 cm on the Iris). A component the caller cannot estimate (velocity without a young
estimate, climb rate without a height source) is left out of the feedback (its error taken
as zero), so the regulator then only levels and holds rates.

Velocity without a fresh measurement comes from `DeadReckoning`: the nominal model's
thrust along the measured attitude, integrated from the last measured velocity.

Saturation keeps the torque: the collective part of the command is clipped into the range
the differential part leaves free, and only if no collective fits is the differential part
scaled down.

`flightctl serve` flies it in LEVEL/DESCEND (see `failsafe.py`) on the freshest estimate of
each part of the state (`FreshestState`); `flightctl sitl`'s command-loss failsafe flies the
same regulator on its own IMU attitude, barometric climb rate and EKF velocity (measured
while its external aiding lasts, dead-reckoned after), as an autopilot's descent does.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from flightctl.config import VehicleConfig
from flightctl.model import (
    NU,
    NX,
    QUAT,
    RATE,
    VEL,
    allocation_matrix,
    continuous_dynamics,
    hover_state,
    rotation_matrix,
)
from flightctl.service.clearance import Clearance, HoldPlan, Plan
from hw_interface.autopilot import (
    NO_LIMITS,
    AttitudeSample,
    HeightSample,
    decode_attitude_quaternion,
    decode_vfr_hud,
)
from hw_interface.odometry import Plausibility

log = logging.getLogger("flightctl.failsafe")

REGULATED_STATE = (3, 4, 5, 7, 8, 10, 11, 12)
"""Indices into x of z: velocity, tilt quaternion x/y, body rates."""

STATE_WEIGHTS = (8.0, 8.0, 16.0, 400.0, 400.0, 0.5, 0.5, 1.0, 20.0, 20.0)
"""Diagonal of Q for (z, d): levelling first (tilt), then the displacement from the hold
point and the climb rate, velocity, body rates last. The displacement's weight was 2: with
the Fig. 5 dp's 2 cm CoM offset the hold then stood about 0.5 m off its point to make the
torque that balances the offset, and after a STOP_SHORT brake that overshot towards the
aperture's wall it crept back only 4 cm before the IMU's attitude bias carried it into
the wall in the descent (in-process, truth + 0.5 deg bias in four directions: two of four
into the wall); at 20 it flies back towards the take-over point (none)."""

DISPLACEMENT_CLIP_M = 0.6
"""The displacement error is clipped to this norm: far from its hold point (a PASS's hold
beyond the wall, overshot by the brake) the regulator comes back at a bounded speed
(unclipped, the pass of `tests/test_clearance.py` touched down at 0.55 m/s across)."""

BRAKE_STATE_WEIGHTS = (60.0, 60.0, 16.0, 200.0, 200.0, 0.5, 0.5, 1.0, 2.0, 2.0)
"""Q of the brake gain: the horizontal velocity weighs 7.5 times more, the tilt half as
much. Flown while the believed horizontal speed is above `BRAKE_OFF_M_S` after taking
over (`GuidedDescent`): from 1.5 m/s at 29 deg tilt (pitching back) it stops in about
0.47 m instead of 0.66 m, tilting to about 50 deg (the aperture's wall is 0.6-0.7 m ahead
of a fault at 0.25 s). The tilt weight 400 of the hold gain held the braking tilt to
47 deg: from the aperture's pitch-up with the Fig. 5 dp at 1.7 m/s (taken over at
0.34 s) it stopped 1 mm short of the wall and crept into it; at 200 it stops 3 cm
shorter, at 51 deg."""

BRAKE_ON_M_S = 0.5
BRAKE_OFF_M_S = 0.2
"""The brake engages above 0.5 m/s (believed) and is left below 0.2 m/s."""

BRAKE_SPEED_CLIP_M_S = 2.0
"""The brake's velocity error is clipped to this norm: it bounds the braking tilt."""

BRAKE_FORWARD_TILT_DEG = 10.0
BRAKE_BACK_TILT_DEG = 20.0
"""The brake's collective (`LevelRegulator.brake_collective`): while the thrust axis leans
more than BRAKE_FORWARD_TILT_DEG towards the motion, the least collective that keeps the
roll and pitch torque; while it leans more than BRAKE_BACK_TILT_DEG against it, the most.
The LQR, linear at hover, holds the collective near hover and the yaw torque balanced: on
the aperture at 51 deg taken over at 0.30 s (1.64 m/s, 41 deg towards the wall) it kept
speeding up to 2.27 m/s while it turned round and braked at half the thrust the rotors
have, into the wall (x 0.907 m). Shaped, it stops at 0.777 m; an ideal controller (IPOPT,
tilt <= 60 deg, the true state) at 0.739 m. Its structure is the same: one rotor pair
at its limits for the torque, the other pair at zero thrust while leaning forward and at
full thrust once leaning back, the yaw torque left to the yaw-rate loop afterwards (the
body turns at most ~1.2 rad/s in yaw)."""

INPUT_WEIGHT = 10.0
"""R = INPUT_WEIGHT * I on u in model units (u_h ~ 0.7 on the Iris).

Chosen for delay margin: the gain is designed as if the command acted at once, but in the
service it acts 5-25 ms after the attitude was sampled (the autopilot's sample age, the
link, the plant's next step). With R = I the roll/pitch-rate loop was unstable at one
period (20 ms) of delay: the rotors chattered between their limits, and the torque-first
saturation took the collective away (touchdowns at 1.0-1.06 m/s on the aperture). With
R = 10 I and a lighter rate weight the plant flown by the 50 Hz regulator with IMU and
baro noise descends at the set rate with 0-35 ms of delay (at 40 ms: 0.8 m/s), still
levels from 60 deg at 3 rad/s in about 0.3 s, and passes less sensor noise to the
rotors (`tests/test_degraded.py`)."""



def split_attitude(q_enu_flu: np.ndarray) -> tuple[float, np.ndarray]:
    """q = q_yaw(psi) (x) q_tilt: return (psi [rad], q_tilt (w, x, y, 0) as (4,)).

    The tilt's axis is horizontal and the same in the body and the heading frame.
    """
    w, x, y, z = (float(c) for c in q_enu_flu)
    w_t = math.hypot(w, z)
    if w_t < 1e-9:                               # upside down: the heading is undefined
        return 0.0, np.array([0.0, x, y, 0.0]) / max(math.hypot(x, y), 1e-12)
    c, s = w / w_t, z / w_t
    return 2.0 * math.atan2(z, w), np.array([w_t, c * x + s * y, c * y - s * x, 0.0])


def tilt_rad(q_enu_flu: np.ndarray) -> float:
    """Angle between the body z axis and the world's up [rad]."""
    r33 = 1.0 - 2.0 * (float(q_enu_flu[1]) ** 2 + float(q_enu_flu[2]) ** 2)
    return math.acos(min(1.0, max(-1.0, r33)))


def hover_linearisation(vehicle: VehicleConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u_eq (4,), A (13, 13), B (13, 4)) of the nominal model at level hover.

    u_eq solves the (input-affine) dynamics for zero acceleration, so a nominal CoM offset
    gives the asymmetric hover input it needs.
    """
    f = continuous_dynamics(vehicle)
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    p = ca.DM(vehicle.nominal_params)
    jac = ca.Function("hover_jacobians", [x, u], [f(x, u, p), ca.jacobian(f(x, u, p), x),
                                      ca.jacobian(f(x, u, p), u)])
    x_h = hover_state([0.0, 0.0, 0.0])
    u0 = np.full(NU, vehicle.hover_input)
    rows = [5, 10, 11, 12]                       # climb and angular accelerations
    f0, _, b0 = (np.array(m) for m in jac(x_h, u0))
    u_eq = u0 - np.linalg.solve(b0[rows], f0[rows, 0])
    _, a, b = (np.array(m) for m in jac(x_h, u_eq))
    return u_eq, a, b


def discrete_riccati(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray,
                     tol: float = 1e-10, max_iter: int = 100) -> np.ndarray:
    """P of the discrete algebraic Riccati equation by structured doubling.

    scipy's QZ-based solver reports an ill-conditioned pencil for this model at 5 ms (the
    vehicle's rate); doubling converges quadratically and needs no reordering.
    """
    n = a.shape[0]
    a_k, g_k, h_k = a.copy(), b @ np.linalg.solve(r, b.T), q.copy()
    for _ in range(max_iter):
        w = np.linalg.inv(np.eye(n) + g_k @ h_k)
        a_next = a_k @ w @ a_k
        g_k = g_k + a_k @ w @ g_k @ a_k.T
        h_next = h_k + a_k.T @ h_k @ w @ a_k
        done = np.linalg.norm(h_next - h_k) <= tol * max(1.0, np.linalg.norm(h_next))
        a_k, h_k = a_next, h_next
        if done:
            return 0.5 * (h_k + h_k.T)
    raise RuntimeError("discrete Riccati equation: doubling did not converge")


@dataclass(frozen=True)
class RegulatorInput:
    """What the regulator is fed; None where no estimate is fresh enough."""

    q_enu_flu: np.ndarray                 # (4,)
    omega_flu_rad_s: np.ndarray           # (3,)
    velocity_enu_m_s: np.ndarray | None = None    # (3,) or (2,): horizontal part used
    climb_m_s: float | None = None
    displacement_enu_m: np.ndarray | None = None  # (2,) since the regulator took over


class LevelRegulator:
    """u = u_eq - K (z - z_ref), saturated keeping the torque (see the module docstring).

    Parameters
    ----------
    vehicle : VehicleConfig
        The nominal model's vehicle.
    period_s : float
        Period the regulator runs at (the gain is designed for it).
    """

    def __init__(self, vehicle: VehicleConfig, period_s: float,
                 state_weights=STATE_WEIGHTS, input_weight: float = INPUT_WEIGHT,
                 brake_weights=BRAKE_STATE_WEIGHTS):
        self.vehicle = vehicle
        self.period_s = period_s
        self.u_eq, a_full, b_full = hover_linearisation(vehicle)
        idx = list(REGULATED_STATE)
        a, b = a_full[np.ix_(idx, idx)], b_full[idx]
        n, m = a.shape[0], b.shape[1]
        # augmented with the horizontal displacement d = integral of v_xy: position hold
        # on dead reckoning, which also takes up a CoM offset's torque (a velocity-only
        # loop would balance it with a standing drift)
        a_aug = np.zeros((n + 2, n + 2))
        a_aug[:n, :n] = a
        a_aug[n:, 0:2] = np.eye(2)
        b_aug = np.vstack([b, np.zeros((2, m))])
        block = np.zeros((n + 2 + m, n + 2 + m))
        block[:n + 2, :n + 2], block[:n + 2, n + 2:] = a_aug, b_aug
        phi = scipy.linalg.expm(block * period_s)
        self.a_d, self.b_d = phi[:n + 2, :n + 2], phi[:n + 2, n + 2:]
        self.gain = self._lqr_gain(state_weights, input_weight)
        self.brake_gain = self._lqr_gain(brake_weights, input_weight)
        self.u_min, self.u_max = vehicle.input_min, vehicle.input_max
        # the collective's freedom at a fixed roll and pitch torque: u + N w, N (4, 2) the
        # null space of the roll/pitch rows of the allocation; the box u_min <= u + N w <=
        # u_max is G w <= h, and the extreme collectives are at vertices of that polygon
        # (two active rows): each pair's inverse, computed once
        torque_rp = allocation_matrix(vehicle)[1:3]
        self._null = scipy.linalg.null_space(torque_rp)
        self._g = np.vstack([self._null, -self._null])
        pairs = [(i, j) for i in range(8) for j in range(i + 1, 8)
                 if abs(np.linalg.det(self._g[[i, j]])) > 1e-9]
        self._pairs = np.array(pairs)
        self._pair_inv = np.array([np.linalg.inv(self._g[[i, j]]) for i, j in pairs])

    def _lqr_gain(self, state_weights, input_weight: float) -> np.ndarray:
        q = np.diag(state_weights)
        r = input_weight * np.eye(self.b_d.shape[1])
        p = discrete_riccati(self.a_d, self.b_d, q, r)
        return np.linalg.solve(r + self.b_d.T @ p @ self.b_d, self.b_d.T @ p @ self.a_d)

    def regulated_state(self, inp: RegulatorInput, climb_ref_m_s: float) -> np.ndarray:
        """z - z_ref (10,), with zero error where no estimate is given."""
        yaw, q_tilt = split_attitude(inp.q_enu_flu)
        c, s = math.cos(yaw), math.sin(yaw)
        err = np.zeros(len(REGULATED_STATE) + 2)
        if inp.velocity_enu_m_s is not None:
            vx, vy = float(inp.velocity_enu_m_s[0]), float(inp.velocity_enu_m_s[1])
            err[0:2] = (c * vx + s * vy, -s * vx + c * vy)
        if inp.climb_m_s is not None:
            err[2] = inp.climb_m_s - climb_ref_m_s
        err[3:5] = q_tilt[1:3]
        err[5:8] = inp.omega_flu_rad_s
        if inp.displacement_enu_m is not None:
            dx, dy = float(inp.displacement_enu_m[0]), float(inp.displacement_enu_m[1])
            err[8:10] = (c * dx + s * dy, -s * dx + c * dy)
            far = float(np.hypot(err[8], err[9]))
            if far > DISPLACEMENT_CLIP_M:
                err[8:10] *= DISPLACEMENT_CLIP_M / far
        return err

    def command(self, inp: RegulatorInput, climb_ref_m_s: float = 0.0,
                brake: bool = False) -> np.ndarray:
        """Rotor command in model units (4,), inside [u_min, u_max]; `brake`: the brake
        gain, on a velocity error clipped to `BRAKE_SPEED_CLIP_M_S`."""
        err = self.regulated_state(inp, climb_ref_m_s)
        if not brake:
            return self.saturate(self.u_eq - self.gain @ err)
        speed = float(np.hypot(err[0], err[1]))
        if speed > BRAKE_SPEED_CLIP_M_S:
            err[0:2] *= BRAKE_SPEED_CLIP_M_S / speed
        u = self.saturate(self.u_eq - self.brake_gain @ err)
        if inp.velocity_enu_m_s is None:
            return u
        return self.brake_collective(u, inp.q_enu_flu, inp.velocity_enu_m_s)

    def brake_collective(self, u: np.ndarray, q_enu_flu, velocity_enu_m_s) -> np.ndarray:
        """The brake's collective (see `BRAKE_FORWARD_TILT_DEG`): `u` with the same roll
        and pitch torque and the least (leaning towards the motion) or most (leaning
        against it) collective inside the rotor limits; else `u` as it is."""
        v = np.asarray(velocity_enu_m_s, dtype=float)[0:2]
        speed = float(np.hypot(*v))
        if speed < 1e-6:
            return u
        axis = rotation_matrix(np.asarray(q_enu_flu, dtype=float))[:, 2]
        lean = float(np.dot(axis[0:2], v / speed))       # sin of the tilt along the motion
        if lean > math.sin(math.radians(BRAKE_FORWARD_TILT_DEG)):
            sign = -1.0
        elif lean < -math.sin(math.radians(BRAKE_BACK_TILT_DEG)):
            sign = 1.0
        else:
            return u
        h = np.concatenate([self.u_max - u, u - self.u_min])
        w = np.einsum("pij,pj->pi", self._pair_inv, h[self._pairs])     # (P, 2) vertices
        feasible = np.all(w @ self._g.T <= h + 1e-9, axis=1)
        if not np.any(feasible):
            return u
        gain = sign * (w @ self._null.sum(axis=0))
        gain[~feasible] = -np.inf
        best = int(np.argmax(gain))
        if gain[best] <= 0.0:
            return u
        return np.clip(u + self._null @ w[best], self.u_min, self.u_max)

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """Clip the collective into what the differential part leaves; scale the
        differential part only when no collective fits."""
        mean = float(np.mean(u))
        diff = u - mean
        lo, hi = self.u_min - float(np.min(diff)), self.u_max - float(np.max(diff))
        if lo <= hi:
            return np.clip(min(max(mean, lo), hi) + diff, self.u_min, self.u_max)
        centre = 0.5 * (self.u_min + self.u_max)
        spread = float(np.max(np.abs(diff)))
        scale = (0.5 * (self.u_max - self.u_min)) / spread
        return np.clip(centre + scale * diff, self.u_min, self.u_max)


class DeadReckoning:
    """Horizontal velocity and position from the last known ones, propagated with the
    nominal model: thrust (from the commands sent) along the measured attitude.

    While younger than `young_s` since the last measurement the velocity is the
    propagated absolute value; after that its absolute value is no longer believed and is
    taken as zero at that moment, and only changes from then on are propagated (so the
    regulator still holds against a drift it can see in the attitude). The position is the
    last fix (`measured(..., position_enu_m=...)`; without one, relative to the first
    measurement) integrated on; the regulator's displacement is its offset from the hold
    point (`hold_here`, `hold_at`).
    """

    def __init__(self, vehicle: VehicleConfig, young_s: float):
        self.young_s = young_s
        self.mass_kg = vehicle.mass_kg
        self.thrust_per_u_n = vehicle.thrust_coefficient * vehicle.input_scale_rad2_s2
        self.gravity_m_s2 = vehicle.gravity_m_s2
        self.velocity_enu = np.zeros(2)
        self.position_enu = np.zeros(2)
        self.hold_enu = np.zeros(2)
        self._t = None
        self._measured_t = -math.inf
        self._axis: np.ndarray | None = None  # thrust axis (x, y) at _t, when known
        self._axis_z = 1.0
        self.known = False                   # ever measured

    @property
    def displacement_enu(self) -> np.ndarray:
        """Position minus hold point (2,)."""
        return self.position_enu - self.hold_enu

    @property
    def believed(self) -> bool:
        """Whether the velocity is still the propagated measured one (young)."""
        return self.known and math.isfinite(self._measured_t)

    def measured(self, velocity_enu_m_s, t_s: float, position_enu_m=None,
                 q_enu_flu=None) -> None:
        """A measured velocity, and position and attitude if known (else the position
        integrates on)."""
        if position_enu_m is not None:
            self.position_enu = np.array(position_enu_m[0:2], dtype=float)
        elif self._t is not None and t_s > self._t:
            self.position_enu = self.position_enu + self.velocity_enu * (t_s - self._t)
        self.velocity_enu = np.array(velocity_enu_m_s[0:2], dtype=float)
        self._t = self._measured_t = t_s
        self._axis = None
        if q_enu_flu is not None:
            axis = rotation_matrix(np.asarray(q_enu_flu, float))[:, 2]
            self._axis, self._axis_z = axis[0:2], float(axis[2])
        self.known = True

    @property
    def tilt_acceleration_enu(self) -> np.ndarray:
        """Horizontal acceleration (2,) of the last known tilt at the thrust that holds the
        height: g tan(tilt) along the tilt (zero before an attitude is known)."""
        if self._axis is None:
            return np.zeros(2)
        return self.gravity_m_s2 * self._axis / max(self._axis_z, 0.2)

    def hold_here(self) -> None:
        """The regulator holds the position it has now."""
        self.hold_enu = self.position_enu.copy()

    def hold_at(self, xy_m) -> None:
        self.hold_enu = np.array(xy_m[0:2], dtype=float)

    def propagate(self, t_s: float, q_enu_flu, u_model) -> None:
        if not self.known or self._t is None or t_s <= self._t:
            return
        if t_s - self._measured_t > self.young_s and math.isfinite(self._measured_t):
            self.velocity_enu[:] = 0.0       # the absolute value is no longer believed
            self._measured_t = math.inf
        dt = t_s - self._t
        thrust_n = self.thrust_per_u_n * float(np.sum(u_model))
        axis3 = rotation_matrix(np.asarray(q_enu_flu, float))[:, 2]
        axis, self._axis_z = axis3[0:2], float(axis3[2])
        # the thrust axis turned over the interval (4-6 deg a step while braking): its mean,
        # not its end, tilts the thrust (the end alone lagged 0.09 m/s behind the truth
        # after 0.2 s of braking)
        mean_axis = axis if self._axis is None else 0.5 * (axis + self._axis)
        acc = mean_axis * thrust_n / self.mass_kg
        self.position_enu = self.position_enu + self.velocity_enu * dt + 0.5 * acc * dt * dt
        self.velocity_enu = self.velocity_enu + acc * dt
        self._t, self._axis = t_s, axis


class GuidedDescent:
    """The regulator as both sides fly it after taking over: the brake first, then the
    hold; the hold point and the climb rate kept clear of the scene's obstacles
    (`clearance.Clearance`); the height dead-reckoned on the climb rate from the last fix.

    Parameters
    ----------
    regulator : LevelRegulator
    clearance : Clearance or None
        None: no obstacles (stop where the braking ends, descend anywhere).
    """

    def __init__(self, regulator: LevelRegulator, clearance: Clearance | None = None):
        self.regulator = regulator
        self.clearance = clearance if clearance is not None else Clearance()
        self.plan: HoldPlan | None = None
        self.braking = False
        self.height_m: float | None = None
        self.climb_m_s = 0.0
        self._height_t: float | None = None

    def height_fixed(self, height_m: float, t_s: float, climb_m_s: float | None = None) -> None:
        """A measured height (the external estimate's z) and climb rate, if known."""
        self.height_m, self._height_t = float(height_m), t_s
        if climb_m_s is not None:
            self.climb_m_s = float(climb_m_s)

    def take_over(self, dr: DeadReckoning) -> HoldPlan:
        """Choose where to hold (from the dead-reckoned position and believed velocity)."""
        v = dr.velocity_enu if dr.believed else np.zeros(2)
        z = self.height_m if self.height_m is not None else math.inf
        a = dr.tilt_acceleration_enu if dr.believed else np.zeros(2)
        self.plan = self.clearance.plan([*dr.position_enu, z], v, a, self.climb_m_s)
        log.warning("failsafe plan %s: from (%.2f, %.2f, %.2f) m at (%.2f, %.2f) m/s, tilt "
                    "acceleration (%.1f, %.1f) m/s^2, climb %.2f m/s; hold at (%.2f, %.2f) m",
                    self.plan.kind.value, *dr.position_enu, z, *v, *a, self.climb_m_s,
                    *self.plan.hold_xy_m)
        dr.hold_at(self.plan.hold_xy_m)
        self.braking = (self.plan.kind is not Plan.PASS
                        and float(np.hypot(*v)) > BRAKE_ON_M_S)
        return self.plan

    def advance_height(self, t_s: float, climb_m_s: float | None) -> None:
        """Dead-reckon the height to t_s on the climb rate (the last fix's, then the
        autopilot's): the take-over plan and each command see the height of now (the plan
        once judged a vehicle 0.1 m below the gap that had climbed into it since)."""
        if (self.height_m is not None and climb_m_s is not None
                and self._height_t is not None and t_s > self._height_t):
            self.height_m += climb_m_s * (t_s - self._height_t)
        self._height_t = t_s
        if climb_m_s is not None:
            self.climb_m_s = float(climb_m_s)

    def command(self, inp: RegulatorInput, climb_ref_m_s: float, t_s: float,
                dr: DeadReckoning) -> np.ndarray:
        self.advance_height(t_s, inp.climb_m_s)
        position = [*dr.position_enu, self.height_m if self.height_m is not None else math.inf]
        if self.clearance.past(self.plan, position) or self.clearance.blocked(self.plan,
                                                                               position):
            self.take_over(dr)               # through the gap: brake and hold from here
        if self.height_m is not None:
            climb_ref_m_s = self.clearance.climb_ref(
                self.plan, [*dr.position_enu, self.height_m], climb_ref_m_s)
        v = inp.velocity_enu_m_s
        speed = float(np.hypot(v[0], v[1])) if v is not None and dr.believed else 0.0
        if speed < BRAKE_OFF_M_S:
            if self.braking and self.plan is not None and self.plan.kind is Plan.HOLD:
                # nothing in the way: hold where the brake ended, not where the plan's
                # stopping estimate put it (up to 0.7 m further on: the hold's pull of
                # 20 then flew it there and it touched down at 0.5-0.7 m/s across)
                dr.hold_at(self.clearance.off_obstacles(dr.position_enu,
                                                        self.height_m or math.inf))
            self.braking = False
        elif speed > BRAKE_ON_M_S and not (self.plan is not None
                                           and self.plan.kind is Plan.PASS):
            self.braking = True        # also when it speeds up after taking over
        return self.regulator.command(inp, climb_ref_m_s, brake=self.braking)


# -- the freshest estimate of each part of the state -------------------------------------------

@dataclass
class _Stamped:
    value: object
    read_s: float                          # loop clock when it was received


SAME_READ_S = 1e-3
"""Messages read within this of each other came in the same poll."""


class FreshestState:
    """Collects the estimates the service still has and builds the regulator's input.

    Attitude and rates: the last valid ODOMETRY while fresh, else the autopilot's
    ATTITUDE_QUATERNION while fresh, else none (then only the autopilot can act). Climb
    rate: the autopilot's height source (VFR_HUD) while fresh, else the odometry's.
    Horizontal velocity: the last valid ODOMETRY, then `DeadReckoning` (young for
    `velocity_young_s`, then assumed zero).

    Parameters
    ----------
    vehicle : VehicleConfig
    fresh_s : float
        A source older than this is not used.
    velocity_young_s : float
        How long the propagated horizontal velocity is believed.
    """

    def __init__(self, vehicle: VehicleConfig, fresh_s: float, velocity_young_s: float,
                 height_fresh_s: float | None = None):
        self.fresh_s = fresh_s
        self.height_fresh_s = fresh_s if height_fresh_s is None else height_fresh_s
        self.odometry: _Stamped | None = None      # x (13,)
        self.attitude: _Stamped | None = None      # (q (4,), omega (3,))
        self.height: _Stamped | None = None        # (height_m, climb_m_s)
        self.velocity = DeadReckoning(vehicle, velocity_young_s)
        self._u_acting: np.ndarray | None = None   # the command sent last (model units)

    def odometry_valid(self, x: np.ndarray, read_s: float) -> None:
        self.odometry = _Stamped(np.asarray(x, dtype=float), read_s)
        self.velocity.measured(x[VEL], read_s, x[0:2], x[QUAT])

    def attitude_received(self, q_enu_flu, omega_flu_rad_s, read_s: float) -> None:
        self.attitude = _Stamped((np.asarray(q_enu_flu, float),
                                  np.asarray(omega_flu_rad_s, float)), read_s)

    def height_received(self, height_m: float, climb_m_s: float, read_s: float) -> None:
        self.height = _Stamped((float(height_m), float(climb_m_s)), read_s)

    def _fresh(self, src: _Stamped | None, now_s: float) -> bool:
        limit = self.height_fresh_s if src is self.height else self.fresh_s
        return src is not None and now_s - src.read_s <= limit

    def attitude_source(self, now_s: float, odometry_ok: bool = True) -> str | None:
        """'odometry', 'attitude' or None: where this cycle's attitude comes from.

        ODOMETRY while it is valid, fresh and not older than the autopilot's attitude (both
        come every step: an odometry that stopped coming is a stale attitude for the
        dead reckoning, 40 ms of a pitch-up missed)."""
        if (odometry_ok and self._fresh(self.odometry, now_s)
                and (self.attitude is None
                     or self.odometry.read_s >= self.attitude.read_s - SAME_READ_S)):
            return "odometry"
        if self._fresh(self.attitude, now_s):
            return "attitude"
        return None

    def height_m(self, now_s: float, odometry_ok: bool = True) -> float | None:
        """Height above the ground: the autopilot's, else the odometry's; None if stale."""
        if self._fresh(self.height, now_s):
            return self.height.value[0]
        if odometry_ok and self._fresh(self.odometry, now_s):
            return float(self.odometry.value[2])
        return None

    def regulator_input(self, now_s: float, odometry_ok: bool = True) -> RegulatorInput | None:
        """The regulator's input from the freshest sources; None without a fresh attitude."""
        src = self.attitude_source(now_s, odometry_ok)
        if src is None:
            return None
        if src == "odometry":
            x = self.odometry.value
            q, omega = x[QUAT], x[RATE]
        else:
            q, omega = self.attitude.value
        climb = None
        if self._fresh(self.height, now_s):
            climb = self.height.value[1]
        elif src == "odometry":
            climb = float(self.odometry.value[5])
        v = self.velocity
        return RegulatorInput(q, omega, v.velocity_enu if v.known else None, climb,
                              v.displacement_enu if v.known else None)

    def propagate(self, now_s: float, u_sent: np.ndarray, odometry_ok: bool = True) -> None:
        """Dead-reckon to now_s (`advance`); `u_sent`, just sent, acts from now on."""
        if self._u_acting is None:
            self._u_acting = np.array(u_sent, dtype=float)
        self.advance(now_s, odometry_ok)
        self._u_acting = np.array(u_sent, dtype=float)

    def advance(self, now_s: float, odometry_ok: bool = True) -> None:
        """Dead-reckon the horizontal velocity to now_s, on the freshest attitude (none
        fresh: no propagation), under the command that acted since the last call: the one
        sent then (integrating the interval under the command sent at its end put the
        thrust of a braking command one period early: the brake's commands swing between
        the rotor limits from one period to the next). Called before a cycle's command as
        well as after it: the take-over and the regulator then see the state of now, not
        of the last cycle (one period behind, 0.19 m/s and 3 cm on the aperture's
        pitch-up)."""
        if self._u_acting is None:
            return
        u_acted = self._u_acting
        src = self.attitude_source(now_s, odometry_ok)
        if src == "attitude":
            self.velocity.propagate(now_s, self.attitude.value[0], u_acted)
        elif src == "odometry":
            self.velocity.propagate(now_s, self.odometry.value[QUAT], u_acted)


class DegradedMode:
    """The service's part for LEVEL/DESCEND: the autopilot's own telemetry in, the
    regulator's command out.

    Parameters
    ----------
    vehicle : VehicleConfig
    period_s : float
        The loop period (the regulator's gain is designed for it).
    attitude_fresh_s, height_fresh_s, velocity_young_s : float
        See `FailsafeConfig`.
    quaternion_tolerance : float
        ATTITUDE_QUATERNION with | |q| - 1 | beyond this is dropped (and counted).
    limits : Plausibility
        The estimate gate's physical limits, applied to the autopilot's telemetry too (a
        finite but absurd climb rate or body rate must not fly the regulator).
    """

    def __init__(self, vehicle: VehicleConfig, period_s: float, attitude_fresh_s: float,
                 height_fresh_s: float, velocity_young_s: float,
                 quaternion_tolerance: float = 1e-2, limits: Plausibility = NO_LIMITS,
                 clearance: Clearance | None = None):
        self.regulator = LevelRegulator(vehicle, period_s)
        self.guide = GuidedDescent(self.regulator, clearance)
        self.state = FreshestState(vehicle, attitude_fresh_s, velocity_young_s,
                                   height_fresh_s)
        self.quaternion_tolerance = quaternion_tolerance
        self.limits = limits
        self.rejected = 0

    def on_message(self, msg, read_s: float) -> bool:
        """ATTITUDE_QUATERNION or VFR_HUD from the vehicle; return whether it was one."""
        kind = msg.get_type()
        if kind == "ATTITUDE_QUATERNION":
            sample = decode_attitude_quaternion(msg, self.quaternion_tolerance, self.limits)
            if isinstance(sample, AttitudeSample):
                self.state.attitude_received(sample.q_enu_flu, sample.omega_flu_rad_s, read_s)
            else:
                self.rejected += 1
            return True
        if kind == "VFR_HUD":
            sample = decode_vfr_hud(msg, self.limits)
            if isinstance(sample, HeightSample):
                self.state.height_received(sample.height_m, sample.climb_m_s, read_s)
            else:
                self.rejected += 1
            return True
        return False

    def odometry_valid(self, x, read_s: float) -> None:
        self.state.odometry_valid(x, read_s)
        self.guide.height_fixed(float(x[2]), read_s, float(x[5]))

    def attitude_ok(self, now_s: float, odometry_ok: bool) -> bool:
        return self.state.attitude_source(now_s, odometry_ok) is not None

    def take_over(self, now_s: float, odometry_ok: bool) -> HoldPlan:
        """The regulator starts flying: where it holds (`GuidedDescent.take_over`), from
        the dead reckoning brought to now."""
        self.state.advance(now_s, odometry_ok)
        inp = self.state.regulator_input(now_s, odometry_ok)
        self.guide.advance_height(now_s, None if inp is None else inp.climb_m_s)
        return self.guide.take_over(self.state.velocity)

    def command(self, now_s: float, climb_ref_m_s: float, odometry_ok: bool):
        """The regulator's command (4,) on the freshest sources, None without an attitude."""
        self.state.advance(now_s, odometry_ok)
        inp = self.state.regulator_input(now_s, odometry_ok)
        if inp is None:
            return None
        return self.guide.command(inp, climb_ref_m_s, now_s, self.state.velocity)

    def sent(self, now_s: float, u_model, odometry_ok: bool) -> None:
        """Dead-reckon under the command that went out."""
        self.state.propagate(now_s, np.asarray(u_model, dtype=float), odometry_ok)


# -- the inputs, kept until the state is read ------------------------------------------------

_FIX, _MESSAGE, _SENT = 0, 1, 2


class PendingInputs:
    """The degraded mode's inputs in arrival order, applied only when its state is read
    (`settle`): each accepted estimate (a fix), each ATTITUDE_QUATERNION and VFR_HUD, each
    command sent. In nominal flight nothing reads that state, and applying every input as
    it came (decoding the autopilot's messages, the fix, the dead reckoning under each
    command: ~80 us of a cycle on a cold cache) was the largest part of the service's own
    work after the send. `settle` leaves the degraded mode as applying each input when it
    came does (`tests/test_degraded_pending.py` compares the two on random sequences);
    what it does not apply cannot change the state:

    * a fix replaces the dead reckoning, the odometry source and the fixed height whole
      (`FreshestState.odometry_valid`: `DeadReckoning.measured` with position and
      attitude; `GuidedDescent.height_fixed`), so the fixes and commands before the last
      fix are dropped; of those commands only the last one's value is kept (it is the
      command acting when the next one goes out, `FreshestState.propagate`);
    * before the first command kept, the fix and the messages commute (none reads what
      another writes) and only the newest valid message of each kind stays in the state:
      those are decoded newest first until one is valid, the older ones never.

    Every `COMPACT_AT` inputs the part before the first command kept is applied that way
    (in nominal flight: the newest fix and one message of each kind, every ten cycles or
    so), so memory stays bounded. The inputs dropped or never decoded are counted in
    `superseded` (the degraded mode's `rejected` counts what it decoded and refused).
    """

    COMPACT_AT = 32

    def __init__(self, mode: DegradedMode):
        self.mode = mode
        self.superseded = 0
        self._log: list[tuple] = []      # (kind, value, time s, odometry_ok)

    def fix(self, x, read_s: float) -> None:
        """An accepted estimate (13,) read at `read_s` (not copied: estimates are
        read-only)."""
        log_ = self._log                 # `_add`, without its call (every cycle)
        log_.append((_FIX, x, read_s, True))
        if len(log_) >= 4 * self.COMPACT_AT:
            self._compact()

    def message(self, msg, read_s: float) -> None:
        """A message from the vehicle; only ATTITUDE_QUATERNION and VFR_HUD are kept."""
        if msg.get_type() in ("ATTITUDE_QUATERNION", "VFR_HUD"):
            log_ = self._log             # `_add`, without its call (every cycle)
            log_.append((_MESSAGE, msg, read_s, True))
            if len(log_) >= 4 * self.COMPACT_AT:
                self._compact()

    def sent(self, now_s: float, u_model, odometry_ok: bool) -> None:
        """A command (4,) went out at `now_s` (copied: the dead reckoning flies it later).
        The log is compacted here, after a command went out, not while a cycle receives
        (only without commands, on the ground, does a longer log compact on receipt)."""
        self._add((_SENT, np.array(u_model, dtype=float), now_s, odometry_ok),
                  self.COMPACT_AT)

    def _add(self, item: tuple, compact_at: int) -> None:
        log_ = self._log
        log_.append(item)
        if len(log_) >= compact_at:
            self._compact()

    def _compact(self) -> None:
        self._apply_head()
        if len(self._log) >= self.COMPACT_AT // 2:     # commands without fixes: all of it
            self.settle()

    def _apply_head(self) -> None:
        """Apply everything before the first command after the last fix (see the class);
        the rest stays, in order."""
        log_, mode = self._log, self.mode
        last_fix = -1
        for i in range(len(log_) - 1, -1, -1):
            if log_[i][0] is _FIX:
                last_fix = i
                break
        end = next((i for i in range(last_fix + 1, len(log_)) if log_[i][0] is _SENT),
                   len(log_))
        acting_u = None
        done: set[str] = set()
        for i in range(end - 1, -1, -1):
            kind, value, t_s, _ = log_[i]
            if kind is _MESSAGE:
                name = value.get_type()
                if name in done:
                    self.superseded += 1
                    continue
                rejected = mode.rejected
                mode.on_message(value, t_s)
                if mode.rejected == rejected:
                    done.add(name)
            elif i == last_fix:
                mode.odometry_valid(value, t_s)
            else:
                if kind is _SENT and acting_u is None:
                    acting_u = value
                self.superseded += 1
        if acting_u is not None:
            mode.state._u_acting = acting_u
        del log_[:end]

    def settle(self) -> DegradedMode:
        """The degraded mode with every input so far applied (as if each had been applied
        when it came)."""
        log_ = self._log
        if log_:
            self._apply_head()
            mode = self.mode
            for kind, value, t_s, odometry_ok in log_:
                if kind is _MESSAGE:
                    mode.on_message(value, t_s)
                else:                # no fix after the first command kept: all sent
                    mode.sent(t_s, value, odometry_ok)
            log_.clear()
        return self.mode
