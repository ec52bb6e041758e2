"""Quadrotor model (Sect. IV-A) against hand calculations, physics and finite differences."""

import numpy as np
import pytest

from flightctl.config import load_vehicle
from flightctl.model import (
    NP,
    NU,
    NX,
    allocation_matrix,
    continuous_dynamics,
    hover_state,
    linearised_step,
    rk4,
)
from sitl.plant import Plant

VEHICLES = ("iris_sim", "mk_experiment")


def _skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _random_state(rng, speed=1.0, rate=1.0):
    x = np.zeros(NX)
    x[0:3] = rng.normal(size=3)
    x[3:6] = speed * rng.normal(size=3)
    q = rng.normal(size=4)
    x[6:10] = q / np.linalg.norm(q)
    x[10:13] = rate * rng.normal(size=3)
    return x


@pytest.mark.parametrize("name", VEHICLES)
def test_hover_is_an_equilibrium_of_the_rk4_step(name):
    v = load_vehicle(name)
    # u_h = m g / (4 k_f) by hand, in input units.
    u_h = (v.mass_robot_kg + v.payload_mass_kg) * v.gravity_m_s2 / (
        4 * v.thrust_coefficient * v.input_scale_rad2_s2)
    assert v.hover_input == pytest.approx(u_h, rel=1e-12)
    step = rk4(continuous_dynamics(v), 0.02, 1)
    x_h = hover_state([0.3, -1.2, 2.0])
    x_next = np.array(step(x_h, np.full(NU, u_h), v.nominal_params)).ravel()
    np.testing.assert_allclose(x_next, x_h, atol=1e-12)


@pytest.mark.parametrize("com", [(0.0, 0.0, 0.0), (0.05, -0.03, 0.02)])
def test_free_fall_with_zero_input(com):
    # With u = 0 only gravity acts, uniformly: the body falls with -g whatever its attitude and
    # CoM offset, and does not start to rotate (gravity exerts no torque about the CoM).
    v = load_vehicle("iris_sim")
    g = v.gravity_m_s2
    dt, steps = 0.01, 100
    step = rk4(continuous_dynamics(v), dt, 1)
    x = hover_state([1.0, 2.0, 10.0])
    q = np.array([np.cos(0.3), np.sin(0.3) * 0.6, 0.0, np.sin(0.3) * 0.8])  # tilted
    x[6:10] = q
    p = (*com, v.payload_mass_kg)
    for _ in range(steps):
        x = np.array(step(x, np.zeros(NU), p)).ravel()
    t = dt * steps
    np.testing.assert_allclose(x[0:3], [1.0, 2.0, 10.0 - g * t**2 / 2], atol=1e-12)
    np.testing.assert_allclose(x[3:6], [0.0, 0.0, -g * t], atol=1e-12)
    np.testing.assert_allclose(x[6:10], q, atol=1e-12)
    np.testing.assert_allclose(x[10:13], 0.0, atol=1e-12)


def _newton_euler_by_hand(v, g_c, m_p, thrust, torque, R, w):
    """The paper's 6x6 system after Table II, in numpy."""
    m = v.mass_robot_kg + m_p
    grav = v.gravity_m_s2
    ixx, iyy, izz = v.inertia_kg_m2
    dz = v.payload_offset_z_m
    J = np.diag([ixx + m_p * dz**2, iyy + m_p * dz**2, izz])
    e3 = np.array([0.0, 0.0, 1.0])
    g_c, w = np.asarray(g_c, float), np.asarray(w, float)
    f_tot = thrust * e3 - m * grav * R.T @ e3 - m * _skew(w) @ _skew(w) @ g_c
    tau_tot = torque - m * grav * _skew(g_c) @ R.T @ e3 - _skew(w) @ J @ w
    spatial = np.block([[m * np.eye(3), -m * _skew(g_c)], [m * _skew(g_c), J]])
    acc = np.linalg.solve(spatial, np.concatenate([f_tot, tau_tot]))
    return acc[:3], acc[3:]


@pytest.mark.parametrize("offset", [0.02, -0.03])
@pytest.mark.parametrize("axis", [0, 1])
def test_com_offset_torque_matches_newton_euler_by_hand(axis, offset):
    v = load_vehicle("iris_sim")
    f_c = continuous_dynamics(v)
    g_c = np.zeros(3)
    g_c[axis] = offset
    x = hover_state([0.0, 0.0, 1.0])
    u_h = v.hover_input
    x_dot = np.array(f_c(x, np.full(NU, u_h), (*g_c, v.payload_mass_kg))).ravel()
    thrust = 4 * u_h * v.thrust_coefficient * v.input_scale_rad2_s2
    nu, alpha = _newton_euler_by_hand(v, g_c, v.payload_mass_kg, thrust, np.zeros(3),
                                      np.eye(3), np.zeros(3))
    np.testing.assert_allclose(x_dot[10:13], alpha, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(x_dot[3:6], nu, rtol=1e-10, atol=1e-12)  # R = I at hover
    assert np.linalg.norm(alpha) > 1.0  # a real torque, rad/s^2
    if axis == 0:
        # CoM forward (+x), body level: gravity pulls the nose down, i.e. a positive rotation
        # about +y (FLU, right hand: x goes to -z).
        assert np.sign(alpha[1]) == np.sign(offset)
        assert abs(alpha[0]) < 1e-9 and abs(alpha[2]) < 1e-9
    else:
        # CoM to the left (+y): the left side goes down, a negative rotation about +x.
        assert np.sign(alpha[0]) == -np.sign(offset)
        assert abs(alpha[1]) < 1e-9 and abs(alpha[2]) < 1e-9


def test_general_state_matches_newton_euler_by_hand():
    # Away from hover: tilted, rotating, offset CoM, unequal inputs.
    v = load_vehicle("mk_experiment")
    f_c = continuous_dynamics(v)
    rng = np.random.default_rng(3)
    x = _random_state(rng, rate=2.0)
    u = rng.uniform(0.5, 1.5, size=NU)
    p = np.array([0.03, -0.02, 0.04, 0.35])
    x_dot = np.array(f_c(x, u, p)).ravel()
    qw, qx, qy, qz = x[6:10]
    R = np.array([[1 - 2 * (qy**2 + qz**2), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                  [2 * (qx * qy + qw * qz), 1 - 2 * (qx**2 + qz**2), 2 * (qy * qz - qw * qx)],
                  [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx**2 + qy**2)]])
    wrench = _wrench_by_hand(v, u)
    nu, alpha = _newton_euler_by_hand(v, p[:3], p[3], wrench[0], wrench[1:], R, x[10:13])
    w = x[10:13]
    q_dot = 0.5 * np.array([-qx * w[0] - qy * w[1] - qz * w[2],
                            qw * w[0] + qy * w[2] - qz * w[1],
                            qw * w[1] + qz * w[0] - qx * w[2],
                            qw * w[2] + qx * w[1] - qy * w[0]])
    np.testing.assert_allclose(x_dot[0:3], x[3:6], rtol=1e-12)
    np.testing.assert_allclose(x_dot[3:6], R @ nu, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(x_dot[6:10], q_dot, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(x_dot[10:13], alpha, rtol=1e-10, atol=1e-12)


def _wrench_by_hand(v, u):
    """(f, tau) from each rotor: thrust k_f w^2 along body +z at l (cos a, sin a, 0),
    torque r x F, plus the drag torque opposite to the spin."""
    kf = v.thrust_coefficient * v.input_scale_rad2_s2
    f, tau = 0.0, np.zeros(3)
    for rotor, ui in zip(v.rotors, u, strict=True):
        a = np.deg2rad(rotor.angle_deg)
        r = v.arm_length_m * np.array([np.cos(a), np.sin(a), 0.0])
        F = np.array([0.0, 0.0, kf * ui])
        f += F[2]
        tau += np.cross(r, F)
        # ccw seen from above = spin vector +z; the reaction on the body is -z.
        tau[2] += (-1.0 if rotor.spin == "ccw" else 1.0) * v.moment_ratio_m * F[2]
    return np.array([f, *tau])


@pytest.mark.parametrize("name", VEHICLES)
def test_allocation_matrix(name):
    v = load_vehicle(name)
    T = allocation_matrix(v)
    assert T.shape == (4, 4)
    kf = v.thrust_coefficient * v.input_scale_rad2_s2
    rng = np.random.default_rng(0)
    for _ in range(5):
        u = rng.uniform(0, 2, size=NU)
        np.testing.assert_allclose((T @ u)[0], kf * u.sum(), rtol=1e-14)
        np.testing.assert_allclose(T @ u, _wrench_by_hand(v, u), rtol=1e-12, atol=1e-14)
    base = np.full(NU, v.hover_input)
    np.testing.assert_allclose(T @ base, [4 * kf * v.hover_input, 0, 0, 0], atol=1e-12)
    # Raise rotor 1 (the +y arm, 90 deg): the left side lifts, a positive torque about +x.
    assert v.rotors[1].angle_deg == 90
    raised = base.copy()
    raised[1] += 0.1
    d = T @ raised - T @ base
    assert d[1] == pytest.approx(kf * 0.1 * v.arm_length_m, rel=1e-12)
    assert abs(d[2]) < 1e-14
    # Raise rotor 0 (+x arm): the nose lifts, a negative torque about +y.
    raised = base.copy()
    raised[0] += 0.1
    assert (T @ raised - T @ base)[2] == pytest.approx(-kf * 0.1 * v.arm_length_m, rel=1e-12)
    # Raise a ccw rotor: its drag pushes the body clockwise, negative about +z.
    for i, rotor in enumerate(v.rotors):
        raised = base.copy()
        raised[i] += 0.1
        yaw = (T @ raised - T @ base)[3]
        expected = -v.moment_ratio_m * kf * 0.1 * (1 if rotor.spin == "ccw" else -1)
        assert yaw == pytest.approx(expected, rel=1e-12)
        assert (yaw < 0) == (rotor.spin == "ccw")


def test_linearised_step_matches_central_differences():
    v = load_vehicle("iris_sim")
    step = rk4(continuous_dynamics(v), 0.02, 1)
    lin = linearised_step(step)
    rng = np.random.default_rng(7)
    x = _random_state(rng, rate=1.5)
    u = rng.uniform(0.4, 1.1, size=NU)
    p = np.array([0.02, -0.01, 0.015, 0.3])
    x_next, A, B, M = (np.array(o) for o in lin(x, u, p))
    np.testing.assert_allclose(x_next.ravel(), np.array(step(x, u, p)).ravel(), atol=1e-15)

    def f(xx, uu, pp):
        return np.array(step(xx, uu, pp)).ravel()

    h = 1e-6
    for J, n, arg in ((A, NX, 0), (B, NU, 1), (M, NP, 2)):
        fd = np.zeros((NX, n))
        for j in range(n):
            args_p = [x.copy(), u.copy(), p.copy()]
            args_m = [x.copy(), u.copy(), p.copy()]
            args_p[arg][j] += h
            args_m[arg][j] -= h
            fd[:, j] = (f(*args_p) - f(*args_m)) / (2 * h)
        assert J.shape == (NX, n)
        np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-7)
    # Not a trivial point: the Jacobians carry the coupling through attitude and CoM offset.
    assert np.abs(M).max() > 1e-3 and np.abs(A[3:6, 6:10]).max() > 1e-2


def test_quaternion_norm_plant_and_model():
    v = load_vehicle("iris_sim")
    period = 0.02
    x0 = hover_state([0.0, 0.0, 50.0])
    plant = Plant(v, period, x0)
    u_h = v.hover_input
    for k in range(200):
        # A rotating input pattern: differential pitch, roll and yaw.
        s, c = 0.05 * np.sin(0.3 * k), 0.05 * np.cos(0.3 * k)
        plant.step(np.array([u_h + s, u_h + c + 0.03, u_h - s, u_h - c + 0.03]))
        assert abs(np.linalg.norm(plant.x[6:10]) - 1.0) < 1e-12
    assert np.abs(plant.x[10:13]).max() > 0.1  # it really rotates
    # The RK4 model itself does not renormalise: the drift over 1 s stays small.
    step = rk4(continuous_dynamics(v), period, 1)
    x = x0.copy()
    x[10:13] = [1.0, -2.0, 3.0]
    for _ in range(50):
        x = np.array(step(x, np.full(NU, u_h), v.nominal_params)).ravel()
    drift = abs(np.linalg.norm(x[6:10]) - 1.0)
    assert drift < 1e-6
