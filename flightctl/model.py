"""Quadrotor with a displaced centre of mass (Sect. IV-A), in CasADi.

State x = (r, v, q, w) in R^13: position and velocity in the world frame (ENU, z up),
attitude quaternion q = (qw, qx, qy, qz) rotating body FLU to world, body angular rate w.
Input u = squared rotor speeds divided by `VehicleConfig.input_scale_rad2_s2` (so u is O(1)
and the weights of Tables III/IV are meaningful). Uncertain parameters p = (gx, gy, gz, m_p):
the CoM offset in the body frame and the payload mass.

One model definition serves the controller (RK4, one step per delta_t) and the SITL plant
(RK4 with substeps, true parameters), so prediction and plant can never drift apart.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from flightctl.config import VehicleConfig

NX, NU, NP = 13, 4, 4
POS, VEL, QUAT, RATE = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13)


def allocation_matrix(vehicle: VehicleConfig) -> np.ndarray:
    """T(l, k_f, k_m) of (33): (f, tau_x, tau_y, tau_z) in body FLU = T @ u, shape (4, 4).

    Rotor i sits at l (cos a_i, sin a_i, 0); its thrust k_f w^2 acts along +z; its drag torque
    k_m k_f w^2 opposes its spin (a 'ccw' rotor pushes the body clockwise, -z).
    """
    kf = vehicle.thrust_coefficient * vehicle.input_scale_rad2_s2
    columns = []
    for rotor in vehicle.rotors:
        a = np.deg2rad(rotor.angle_deg)
        px, py = vehicle.arm_length_m * np.cos(a), vehicle.arm_length_m * np.sin(a)
        spin = 1.0 if rotor.spin == "ccw" else -1.0
        columns.append([kf, kf * py, -kf * px, -spin * vehicle.moment_ratio_m * kf])
    return np.array(columns).T


def _skew(a):
    return ca.vertcat(ca.horzcat(0, -a[2], a[1]), ca.horzcat(a[2], 0, -a[0]),
                      ca.horzcat(-a[1], a[0], 0))


def rotation_matrix(q):
    """R(q) (body to world) of a unit quaternion (qw, qx, qy, qz); works on SX and numpy."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    if isinstance(q, np.ndarray):
        return np.array(rows, dtype=float)
    return ca.vertcat(*[ca.horzcat(*r) for r in rows])


def continuous_dynamics(vehicle: VehicleConfig) -> ca.Function:
    """f_c(x, u, p) of (34)."""
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("p", NP)
    v, q, w = x[VEL], x[QUAT], x[RATE]
    g_c, m_p = p[0:3], p[3]
    m = vehicle.mass_robot_kg + m_p
    grav = vehicle.gravity_m_s2
    ixx, iyy, izz = vehicle.inertia_kg_m2
    dz2 = vehicle.payload_offset_z_m**2
    J = ca.diag(ca.vertcat(ixx + m_p * dz2, iyy + m_p * dz2, izz))

    wrench = ca.mtimes(ca.DM(allocation_matrix(vehicle)), u)
    thrust, torque = wrench[0], wrench[1:4]
    e3 = ca.DM([0, 0, 1])
    R = rotation_matrix(q)
    gravity_body = ca.mtimes(R.T, e3)
    w_x, g_x = _skew(w), _skew(g_c)
    f_tot = thrust * e3 - m * grav * gravity_body - m * ca.mtimes(w_x, ca.mtimes(w_x, g_c))
    tau_tot = torque - m * grav * ca.mtimes(g_x, gravity_body) - ca.mtimes(w_x, ca.mtimes(J, w))
    spatial_inertia = ca.vertcat(ca.horzcat(m * ca.SX.eye(3), -m * g_x),
                                 ca.horzcat(m * g_x, J))
    acc = ca.solve(spatial_inertia, ca.vertcat(f_tot, tau_tot))
    nu, alpha = acc[0:3], acc[3:6]
    qw, qv = q[0], q[1:4]
    q_dot = 0.5 * ca.vertcat(-ca.dot(qv, w), qw * w + ca.cross(qv, w))
    x_dot = ca.vertcat(v, ca.mtimes(R, nu), q_dot, alpha)
    return ca.Function("f_c", [x, u, p], [x_dot], ["x", "u", "p"], ["x_dot"])


def rk4(f_c: ca.Function, dt_s: float, substeps: int = 1, name: str = "F",
        renormalise_quaternion: bool = False) -> ca.Function:
    """x+ = F(x, u, p): `substeps` RK4 steps over dt_s with u held constant; the plant
    renormalises q after each substep, the prediction model does not (it stays smooth)."""
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("p", NP)
    h = dt_s / substeps
    xk = x
    for _ in range(substeps):
        k1 = f_c(xk, u, p)
        k2 = f_c(xk + h / 2 * k1, u, p)
        k3 = f_c(xk + h / 2 * k2, u, p)
        k4 = f_c(xk + h * k3, u, p)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if renormalise_quaternion:
            xk = ca.vertcat(xk[0:6], xk[QUAT] / ca.norm_2(xk[QUAT]), xk[10:13])
    return ca.Function(name, [x, u, p], [xk], ["x", "u", "p"], ["x_next"])


def linearised_step(step: ca.Function) -> ca.Function:
    """(x, u, p) -> (x+, df/dx, df/du, df/dp), Jacobians densified for dense buffers."""
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("p", NP)
    xn = step(x, u, p)
    jac = [ca.densify(ca.jacobian(xn, v)) for v in (x, u, p)]
    return ca.Function("F_lin", [x, u, p], [xn, *jac], ["x", "u", "p"], ["x_next", "A", "B", "M"])


def state_jacobian_pattern(step: ca.Function) -> np.ndarray:
    """(13, 13) bool: where df/dx of `step` can be nonzero (its structural sparsity; the
    densified A of `linearised_step` is exactly 0.0 elsewhere). The gain kernels skip
    those products."""
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("p", NP)
    pattern = np.zeros((NX, NX), dtype=bool)
    rows, cols = ca.jacobian(step(x, u, p), x).sparsity().get_triplet()
    pattern[rows, cols] = True
    return pattern


def hover_state(position_m) -> np.ndarray:
    """Level hover at `position_m`: zero velocity and rate, identity attitude."""
    x = np.zeros(NX)
    x[POS] = position_m
    x[6] = 1.0
    return x
