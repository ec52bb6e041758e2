"""The flight envelope as path constraints of the OCP, and the plant's judgement of it.

Every limit is a row lower <= G x_{i+1} <= upper on every stage x_1..x_N, linearised at
the RTI guess x_bar (G = dh/dx there), so that it condenses onto u exactly as the aperture
row does. The rows, one per stage each:

* height      z >= floor_z + floor_margin (and <= ceiling, geofence z): linear.
* tilt        h = 2 (qx^2 + qy^2) - (1 - cos(max_tilt)) <= 0, i.e. cos(tilt) >= cos(max),
              since the body z axis has world z component 1 - 2 (qx^2 + qy^2). Convex in q:
              its linearisation under-estimates h, so the row is looser than h away from the
              guess and the RTI iterates onto h (at a level guess G = 0 and the row is inert).
* speed_h     |(vx, vy)| <= max: convex, linearised along the guess's direction
              v_bar / |v_bar| (the supporting half-plane); inert while |v_bar| < 0.1 m/s,
              where the direction is undefined and the limit far away.
* speed_v     |vz| <= max: linear.
* geofence_x, geofence_y: linear (geofence z goes into the height row).
* keep_out_k  outside box k (inflated by keep_out_margin_m): non-convex. Linearised per
              stage by the face of the box that the stage's guess is furthest outside of
              (largest signed separation; least deep inside of, if it is in): the
              half-space beyond that face holds the guess and excludes the whole box, a
              convex inner approximation, so a plan that keeps its rows never enters the
              box. A stage's face can change between cycles as its guess moves, so the
              plan slides round a corner of the box as the guess does. A box that the
              REFERENCE runs through holds the plan at the face it meets (a local
              solution; tried: choosing the face from the reference instead moves the
              face under the current state, whose violation the per-limit slack then
              spreads over the whole plan, and the plan cut through the box).
* aperture    (37)-(38) as before, on the stages whose guess lies over the footprint, or
              with `aperture_lookahead_s` > 0 whose guess would reach it within that time
              at its own horizontal velocity (`Aperture.reached_within`): a short horizon
              then sees the gap before its guess is over it.

Task tubes (10): with Cov_i = Pi_i W Pi_i' (ST-MPC, ST-MPC-LQR) or Sigma_i (zoRO) of x_i,
rho^h_i = sqrt(G Cov_i G') tightens each bound inwards. With `curvature` (controller
setting `task_tube_curvature`, off by default) the two curved rows also get the second-order
remainder of h over the tube's ellipsoid dx' Cov^-1 dx <= 1, which the first-order tube
misses and the plant does not: tilt, h = 2 (qx^2 + qy^2) exactly quadratic, remainder
2 |dq_xy|^2 <= 2 lambda_max(Cov_qxy); horizontal speed, |v| <= |v_bar| + n.dv +
|dv_perp|^2 / (2 |v_bar|), remainder <= lambda_max(Cov_vxy) / (2 |v_bar|).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from flightctl.config import EnvelopeConfig
from flightctl.model import NX, QUAT

INFINITY = 1e20
SPEED_DIRECTION_MIN_M_S = 0.1    # below: the horizontal speed row is inert
POSITION_TUBE_SCALE_M = 1.0      # rho^h of a position row <= tube_cap_fraction * this
TILT_TOLERANCE_DEG = 2.0         # the plant may exceed max_tilt_deg by this (RTI residual,
SPEED_TOLERANCE_M_S = 0.2        # model error inside E_p) before it counts as a violation
POSITION_TOLERANCE_M = 1e-3      # as the aperture check: plans sit exactly on a bound


class Limit(enum.Enum):
    """The kinds of path-constraint rows; `value` is the name in reports."""

    HEIGHT = "height"
    TILT = "tilt"
    SPEED_HORIZONTAL = "speed_h"
    SPEED_VERTICAL = "speed_v"
    GEOFENCE_X = "geofence_x"
    GEOFENCE_Y = "geofence_y"
    KEEP_OUT = "keep_out"
    APERTURE = "aperture"


@dataclass
class PathRows:
    """The linearised rows of one QP: lower <= G x_{i+1} <= upper for stage i.

    gradient (N, R, 13); lower, upper (N, R) absolute, +-INFINITY where a row is inert;
    rho (N, R) the tightening already applied; labels (R,) row names ("keep_out_0", ...);
    nominal (lower, upper) before the tightening (None: rho is zero).
    """

    gradient: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    rho: np.ndarray
    labels: tuple[str, ...]
    nominal: tuple[np.ndarray, np.ndarray] | None = None

    def untightened(self) -> PathRows:
        """The same rows with rho = 0: only the bounds differ (the gradients do not depend
        on the tubes), so a condensed QP of these rows keeps its matrices."""
        if self.nominal is None:
            return self
        lower, upper = self.nominal
        return PathRows(self.gradient, lower, upper, np.zeros_like(self.rho), self.labels)

    @property
    def n_rows(self) -> int:
        return self.gradient.shape[1]

    def violation(self, x: np.ndarray) -> np.ndarray:
        """(N, R) by how much the states x_{1..N} (N+1, 13) break the (tightened) rows, >= 0."""
        value = np.einsum("nri,ni->nr", self.gradient, x[1:])
        over = np.maximum(value - self.upper, self.lower - value)
        return np.where(np.isfinite(over) & (np.abs(over) < INFINITY / 2),
                        np.maximum(over, 0.0), 0.0)


def _unit(index: int) -> np.ndarray:
    e = np.zeros(NX)
    e[index] = 1.0
    return e


class PathConstraints:
    """All path rows of a scenario: the envelope's and, in the aperture scene, (38)."""

    def __init__(self, envelope: EnvelopeConfig | None, horizon: int, aperture=None,
                 tube_cap_fraction: float = 0.75, curvature: bool = False,
                 aperture_lookahead_s: float = 0.0):
        """`envelope` None: the aperture's rows only (or none). `aperture_lookahead_s`: the
        aperture row also holds on stages whose guess would reach the footprint within
        that time at its own velocity (controller setting of the same name)."""
        self.aperture_lookahead_s = aperture_lookahead_s
        self.envelope = envelope
        self.curvature = curvature and envelope is not None
        self.N = horizon
        self.stage_floor_m: np.ndarray | None = None  # (N,) lowers the floor row per stage
        #                                               (takeoff, landing: service.phases)
        self.aperture = aperture
        if envelope is None:
            self._aperture_only(tube_cap_fraction)
            return
        e = envelope
        gf = e.geofence
        floor = e.floor_z_m + e.floor_margin_m
        ceiling = INFINITY if e.ceiling_z_m is None else e.ceiling_z_m
        if gf is not None:
            floor, ceiling = max(floor, gf.z_range_m[0]), min(ceiling, gf.z_range_m[1])
        self.height_bounds = (floor, ceiling)
        labels = [Limit.HEIGHT, Limit.TILT, Limit.SPEED_HORIZONTAL, Limit.SPEED_VERTICAL]
        if gf is not None:
            labels += [Limit.GEOFENCE_X, Limit.GEOFENCE_Y]
        labels += [Limit.KEEP_OUT] * len(e.keep_out)
        if aperture is not None:
            labels.append(Limit.APERTURE)
        self.limits = tuple(labels)
        k = 0
        names = []
        for lim in self.limits:
            names.append(f"keep_out_{k}" if lim is Limit.KEEP_OUT else lim.value)
            k += lim is Limit.KEEP_OUT
        self.labels = tuple(names)
        self.aperture_row = (self.limits.index(Limit.APERTURE) if aperture is not None
                             else None)
        tilt_room = 1.0 - math.cos(math.radians(e.max_tilt_deg))
        self.tilt_room = tilt_room
        scale = {Limit.TILT: tilt_room, Limit.SPEED_HORIZONTAL: e.max_speed_horizontal_m_s,
                 Limit.SPEED_VERTICAL: e.max_speed_vertical_m_s,
                 Limit.APERTURE: aperture.half_height if aperture is not None else 0.0}
        self.rho_cap = np.array([tube_cap_fraction * scale.get(lim, POSITION_TUBE_SCALE_M)
                                 for lim in self.limits])
        self._fixed = self._constant_rows()

    def _aperture_only(self, tube_cap_fraction: float) -> None:
        self.height_bounds = (-INFINITY, INFINITY)
        self.limits = (Limit.APERTURE,) if self.aperture is not None else ()
        self.labels = tuple(lim.value for lim in self.limits)
        self.aperture_row = 0 if self.aperture is not None else None
        self.rho_cap = np.array([tube_cap_fraction * self.aperture.half_height]
                                if self.aperture is not None else [])
        R = len(self.limits)
        self._fixed = (np.zeros((R, NX)), np.full(R, -INFINITY), np.full(R, INFINITY))

    @property
    def n_rows(self) -> int:
        return len(self.limits)

    def sides(self) -> tuple[np.ndarray, np.ndarray]:
        """(has_lower, has_upper) (R,) of each row, the same in every QP: a soft row needs a
        solver row per side it can have (a tilt or speed limit only an upper one)."""
        has_lower = np.array([lim not in (Limit.TILT, Limit.SPEED_HORIZONTAL, Limit.KEEP_OUT)
                              for lim in self.limits], bool)
        has_upper = np.array([lim is not Limit.HEIGHT or self.height_bounds[1] < INFINITY / 2
                              for lim in self.limits], bool)
        return has_lower, has_upper

    def _constant_rows(self):
        """Gradient and bounds of the rows that do not depend on the guess."""
        R = self.n_rows
        G = np.zeros((R, NX))
        lo, hi = np.full(R, -INFINITY), np.full(R, INFINITY)
        e = self.envelope
        G[0], (lo[0], hi[0]) = _unit(2), self.height_bounds
        G[3], lo[3], hi[3] = _unit(5), -e.max_speed_vertical_m_s, e.max_speed_vertical_m_s
        if e.geofence is not None:
            G[4], (lo[4], hi[4]) = _unit(0), e.geofence.x_range_m
            G[5], (lo[5], hi[5]) = _unit(1), e.geofence.y_range_m
        return G, lo, hi

    def linearise(self, x_bar: np.ndarray, covariance: np.ndarray | None = None,
                  tube_rows: np.ndarray | None = None) -> PathRows:
        """Rows at the guess x_bar (N+1, 13). `covariance` (N, 13, 13) of x_{1..N} gives the
        task tubes of the rows selected by `tube_rows` (R,) bool."""
        N, R = self.N, self.n_rows
        xs = x_bar[1:]
        G0, lo0, hi0 = self._fixed
        G = np.broadcast_to(G0, (N, R, NX)).copy()
        lo = np.broadcast_to(lo0, (N, R)).copy()
        hi = np.broadcast_to(hi0, (N, R)).copy()
        if self.envelope is not None:
            self._envelope_rows(xs, G, lo, hi)
            if self.stage_floor_m is not None:
                lo[:, 0] = np.minimum(lo[:, 0], self.stage_floor_m)
        if self.aperture_row is not None:
            ap = self.aperture
            over = (ap.reached_within(xs[:, :2], xs[:, 3:5], self.aperture_lookahead_s)
                    if self.aperture_lookahead_s > 0.0 else ap.over_footprint(xs[:, :2]))
            r = self.aperture_row
            G[:, r, 2] = 1.0
            lo[:, r] = np.where(over, ap.center_z - ap.half_height, -INFINITY)
            hi[:, r] = np.where(over, ap.center_z + ap.half_height, INFINITY)
        rho = np.zeros((N, R))
        nominal = None
        if covariance is not None and tube_rows is not None and np.any(tube_rows):
            rho = np.sqrt(np.maximum(np.einsum("nri,nij,nrj->nr", G, covariance, G), 0.0))
            if self.curvature:
                rho[:, 1] += curvature_remainder(Limit.TILT, xs, covariance)
                rho[:, 2] += curvature_remainder(Limit.SPEED_HORIZONTAL, xs, covariance)
            rho = np.where(tube_rows[None, :], np.minimum(rho, self.rho_cap[None, :]), 0.0)
            nominal = (lo, hi)
            lo = np.where(lo > -INFINITY / 2, lo + rho, lo)
            hi = np.where(hi < INFINITY / 2, hi - rho, hi)
        return PathRows(G, lo, hi, rho, self.labels, nominal)

    def _envelope_rows(self, xs: np.ndarray, G, lo, hi) -> None:
        """Fill the guess-dependent envelope rows of x_{1..N} = xs (N, 13) in place."""
        R = self.n_rows
        # tilt: 2 (qx^2 + qy^2) <= room, linearised: h(q_bar) + dh (q - q_bar) <= room
        qx, qy = xs[:, QUAT.start + 1], xs[:, QUAT.start + 2]
        G[:, 1, QUAT.start + 1], G[:, 1, QUAT.start + 2] = 4 * qx, 4 * qy
        h_bar = 2 * (qx**2 + qy**2)
        hi[:, 1] = self.tilt_room - h_bar + 4 * (qx**2 + qy**2)
        # horizontal speed: v_bar/|v_bar| . v <= max
        v_xy = xs[:, 3:5]
        speed = np.linalg.norm(v_xy, axis=1)
        moving = speed >= SPEED_DIRECTION_MIN_M_S
        G[:, 2, 3:5] = np.where(moving[:, None], v_xy / np.maximum(speed, 1e-12)[:, None], 0.0)
        hi[:, 2] = np.where(moving, self.envelope.max_speed_horizontal_m_s, INFINITY)
        first_box = self.limits.index(Limit.KEEP_OUT) if Limit.KEEP_OUT in self.limits else R
        for b, box in enumerate(self.envelope.keep_out):
            self._keep_out_rows(box, xs[:, 0:3], G[:, first_box + b], lo[:, first_box + b],
                                hi[:, first_box + b])

    def _keep_out_rows(self, box, p: np.ndarray, G, lo, hi) -> None:
        """Per stage, the face of the (inflated) box that the guess p (N, 3) is furthest
        outside of (least deep inside of), as an upper-bound row (the row's sides are
        fixed, `sides`: x_a >= up_a is written -x_a <= -up_a)."""
        m = self.envelope.keep_out_margin_m
        low = np.array(box.lower) - m
        up = np.array(box.upper) + m
        separation = np.concatenate([low - p, p - up], axis=1)  # (N, 6): -x, -y, -z, +x, ..
        face = np.argmax(separation, axis=1)
        axis = face % 3
        beyond_upper = face >= 3
        n = np.arange(len(p))
        G[:] = 0.0
        G[n, axis] = np.where(beyond_upper, -1.0, 1.0)
        lo[:] = -INFINITY
        hi[:] = np.where(beyond_upper, -up[axis], low[axis])


def _lambda_max_2x2(C: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of symmetric (..., 2, 2), closed form."""
    a, b, c = C[..., 0, 0], C[..., 0, 1], C[..., 1, 1]
    return 0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b * b)


def curvature_remainder(limit: Limit, xs: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """(N,) bound on |h(x_bar + dx) - h(x_bar) - G dx| over dx' Cov^-1 dx <= 1, for the
    curved rows (tilt, horizontal speed; zero where the speed row is inert) at the guess
    xs (N, 13) with Cov (N, 13, 13)."""
    if limit is Limit.TILT:
        q = slice(QUAT.start + 1, QUAT.start + 3)
        return 2.0 * np.maximum(_lambda_max_2x2(covariance[:, q, q]), 0.0)
    if limit is Limit.SPEED_HORIZONTAL:
        speed = np.linalg.norm(xs[:, 3:5], axis=1)
        lam = np.maximum(_lambda_max_2x2(covariance[:, 3:5, 3:5]), 0.0)
        return np.where(speed >= SPEED_DIRECTION_MIN_M_S,
                        lam / (2.0 * np.maximum(speed, SPEED_DIRECTION_MIN_M_S)), 0.0)
    raise ValueError(f"{limit} is linear in x")


# ---------------------------------------------------------------------------------------------
# The plant's judgement


def tilt_deg(q: np.ndarray) -> np.ndarray:
    """Angle between body z and world z of unit quaternions q (..., 4), degrees."""
    q = np.asarray(q)
    cos_tilt = 1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2)
    return np.degrees(np.arccos(np.clip(cos_tilt, -1.0, 1.0)))


class Violation(enum.Enum):
    """What the plant's true state can break; `value` is the key in the reports."""

    GROUND = "ground"                    # z below floor_z_m: contact (ends the flight)
    CEILING = "ceiling"
    TILT = "tilt"
    SPEED_HORIZONTAL = "speed_horizontal"
    SPEED_VERTICAL = "speed_vertical"
    GEOFENCE = "geofence"
    KEEP_OUT = "keep_out"                # inside a keep-out box: collision (ends the flight)


TERMINAL = (Violation.GROUND, Violation.KEEP_OUT)


def violations(envelope: EnvelopeConfig, x: np.ndarray) -> dict[Violation, np.ndarray]:
    """Per violation kind, which of the true states x (K, 13) break the envelope.

    The margins are the controller's (floor_margin_m, keep_out_margin_m): the plant fails
    on contact; tilt and speed count beyond the limit plus TILT_/SPEED_TOLERANCE.
    """
    x = np.atleast_2d(x)
    r, v = x[:, 0:3], x[:, 3:6]
    e = envelope
    tol = POSITION_TOLERANCE_M
    out = {Violation.GROUND: r[:, 2] < e.floor_z_m,
           Violation.TILT: tilt_deg(x[:, QUAT]) > e.max_tilt_deg + TILT_TOLERANCE_DEG,
           Violation.SPEED_HORIZONTAL: np.hypot(v[:, 0], v[:, 1])
           > e.max_speed_horizontal_m_s + SPEED_TOLERANCE_M_S,
           Violation.SPEED_VERTICAL: np.abs(v[:, 2])
           > e.max_speed_vertical_m_s + SPEED_TOLERANCE_M_S}
    out[Violation.CEILING] = (r[:, 2] > e.ceiling_z_m + tol if e.ceiling_z_m is not None
                              else np.zeros(len(x), bool))
    if e.geofence is not None:
        out[Violation.GEOFENCE] = (np.any(r < np.array(e.geofence.lower) - tol, axis=1)
                                   | np.any(r > np.array(e.geofence.upper) + tol, axis=1))
    else:
        out[Violation.GEOFENCE] = np.zeros(len(x), bool)
    inside = np.zeros(len(x), bool)
    for box in e.keep_out:
        inside |= (np.all(r > np.array(box.lower) + tol, axis=1)
                   & np.all(r < np.array(box.upper) - tol, axis=1))
    out[Violation.KEEP_OUT] = inside
    return out


def envelope_metrics(envelope: EnvelopeConfig, x: np.ndarray) -> dict:
    """min_height_m (above the floor), max_tilt_deg, max_speed_m_s and the number of
    samples per violation kind, of the true states x (K, 13)."""
    x = np.atleast_2d(x)
    bad = violations(envelope, x)
    v = x[:, 3:6]
    # elementwise, no reductions but min/max: the same bits in any process (campaigns
    # compare pool and Dask runs exactly)
    speed = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])
    return {"min_height_m": float(np.min(x[:, 2]) - envelope.floor_z_m),
            "max_tilt_deg": float(np.max(tilt_deg(x[:, QUAT]))),
            "max_speed_m_s": float(np.max(speed)),
            "envelope_violations": {k.value: int(np.count_nonzero(m)) for k, m in bad.items()}}


def first_violation(envelope: EnvelopeConfig, x: np.ndarray) -> Violation | None:
    """The first kind broken by the single true state x (13,), in the order of Violation."""
    for kind, broken in violations(envelope, x[None]).items():
        if broken[0]:
            return kind
    return None
