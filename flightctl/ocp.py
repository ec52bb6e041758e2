"""The OCP (20)/(39) of one scenario: least-squares cost and path constraints, linearised.

The cost residuals are linear in (x, u) once the reference is fixed: the attitude residual
(q q_d^-1)_v is linear in q for a given q_d. So the Gauss-Newton Hessian is exact and depends
only on q_d, and the QP cost of a stage follows from the reference alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightctl.model import NU, NX
from flightctl.scenario import Scenario


def attitude_residual_matrix(q_d: np.ndarray) -> np.ndarray:
    """S(q_d) (K, 3, 4) with (q (x) q_d^-1)_v = S(q_d) q, for q_d of shape (K, 4)."""
    p_w, p_v = q_d[:, 0], -q_d[:, 1:4]  # q_d^-1 of a unit quaternion
    S = np.zeros((len(q_d), 3, 4))
    S[:, :, 0] = p_v
    S[:, :, 1:4] = p_w[:, None, None] * np.eye(3)
    # + q_v x p_v = -[p_v]_x q_v
    S[:, 0, 2], S[:, 0, 3] = p_v[:, 2], -p_v[:, 1]
    S[:, 1, 1], S[:, 1, 3] = -p_v[:, 2], p_v[:, 0]
    S[:, 2, 1], S[:, 2, 2] = p_v[:, 1], -p_v[:, 0]
    return S


@dataclass
class StageCosts:
    """Quadratic model of the cost: 1/2 dx' Hx dx + gx' dx per stage, likewise for u.

    Shapes: Hx (N+1, 13, 13), gx (N+1, 13), Hu (N, 4, 4), gu (N, 4).
    """

    Hx: np.ndarray
    gx: np.ndarray
    Hu: np.ndarray
    gu: np.ndarray


class TrackingCost:
    """Cost (35)/(36): sum_i l_x(x_i) + l_u(u_i) + factor * l_x(x_N), l = e' Q e."""

    def __init__(self, scenario: Scenario):
        c = scenario.controller
        w = c.weights
        self.N = c.horizon
        self.state_weight = np.array([*w.position, *w.velocity, *w.attitude, *w.angular_rate])
        self.input_weight = np.array(w.input)
        self.stage_factor = np.ones(self.N + 1)
        self.stage_factor[-1] = c.terminal_weight_factor
        self.u_ref = np.full(NU, scenario.vehicle.hover_input)
        self.Hu = np.broadcast_to(2 * np.diag(self.input_weight), (self.N, NU, NU)).copy()
        self._cached_q_d: np.ndarray | None = None  # the Hessian depends on q_d only

    def _weighted_jacobian(self, q_d: np.ndarray):
        """(J, W J, Hx) for the attitude reference q_d (N+1, 4), reused while q_d repeats."""
        if self._cached_q_d is None or not np.array_equal(q_d, self._cached_q_d):
            J = self.residual_jacobian(q_d)
            weight = self.state_weight[None, :] * self.stage_factor[:, None]
            WJ = weight[:, :, None] * J
            self._cached = (J, WJ, 2 * np.einsum("kri,krj->kij", J, WJ))
            self._cached_q_d = q_d.copy()
        return self._cached

    def residual_jacobian(self, q_d: np.ndarray) -> np.ndarray:
        """d e / d x (K, 12, 13) for the residual e = (r - r_d, v - v_d, (q q_d^-1)_v, w)."""
        J = np.zeros((len(q_d), 12, NX))
        J[:, 0:6, 0:6] = np.eye(6)
        J[:, 6:9, 6:10] = attitude_residual_matrix(q_d)
        J[:, 9:12, 10:13] = np.eye(3)
        return J

    def state_residual(self, x: np.ndarray, ref) -> np.ndarray:
        """e (K, 12) at states x (K, 13) for the reference (pos, vel, quat)."""
        pos, vel, quat = ref
        J = self.residual_jacobian(quat)
        target = np.concatenate([pos, vel, np.zeros((len(pos), 6))], axis=1)
        return np.einsum("kij,kj->ki", J, x) - target

    def quadratic_model(self, x_bar: np.ndarray, u_bar: np.ndarray, ref) -> StageCosts:
        """Gauss-Newton model at the guess (x_bar (N+1, 13), u_bar (N, 4))."""
        pos, vel, quat = ref
        J, WJ, Hx = self._weighted_jacobian(quat)
        e = np.einsum("kij,kj->ki", J, x_bar)
        e[:, 0:3] -= pos
        e[:, 3:6] -= vel
        gx = 2 * np.einsum("kri,kr->ki", WJ, e)
        gu = 2 * self.input_weight * (u_bar - self.u_ref)
        return StageCosts(Hx, gx, self.Hu, gu)

    def value(self, x: np.ndarray, u: np.ndarray, ref) -> tuple[float, float]:
        """(state cost, input cost) of a trajectory x (K, 13), u (K, 4) with unit weights
        per sample (the closed-loop metric of Table V)."""
        e = self.state_residual(x, ref)
        return (float(np.sum(self.state_weight * e**2)),
                float(np.sum(self.input_weight * (u - self.u_ref) ** 2)))


@dataclass
class PathConstraintRows:
    """Linearised h(x_{i+1}) <= 0 of (38) as lower <= z_{i+1} <= upper on stages i.

    `active_stage` (N,) marks the stages whose predicted x_{i+1} lies over the footprint;
    the others carry no constraint. `lower`, `upper` (N,) are absolute heights in m.
    """

    active_stage: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


class ApertureConstraint:
    """(37)-(38): the footprint membership is decided at the linearisation point."""

    state_index = 2  # z

    def __init__(self, scenario: Scenario):
        self.aperture = scenario.aperture
        self.N = scenario.controller.horizon

    def linearise(self, x_bar: np.ndarray, tube_radius_m: np.ndarray | None = None):
        ap = self.aperture
        active = ap.over_footprint(x_bar[1:, :2])
        margin = np.zeros(self.N) if tube_radius_m is None else tube_radius_m
        lower = np.full(self.N, ap.center_z - ap.half_height) + margin
        upper = np.full(self.N, ap.center_z + ap.half_height) - margin
        return PathConstraintRows(active, lower, upper)
