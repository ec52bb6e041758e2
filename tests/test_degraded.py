"""The level-and-descend regulator on the nominal model (flown by an independent RK4 plant
with the true, perturbed parameters), dead reckoning, and the freshest-source selection."""

import math

import numpy as np
import pytest

from flightctl import load_scenario
from flightctl.service.degraded import (
    DeadReckoning,
    FreshestState,
    LevelRegulator,
    RegulatorInput,
    discrete_riccati,
    hover_linearisation,
    split_attitude,
    tilt_rad,
)
from sitl.plant import Plant

VEHICLE = load_scenario("track-B").vehicle
FIG5_DP = (0.02, -0.02, 0.0, 0.05)


def tilted_state(tilt_deg, rate_rad_s, axis=(1.0, 1.0, 0.0), height_m=1.5, v=(0, 0, 0)):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    th = math.radians(tilt_deg)
    x = np.zeros(13)
    x[2], x[3:6] = height_m, v
    x[6], x[7:10] = math.cos(th / 2), math.sin(th / 2) * a
    x[10:13] = rate_rad_s * a          # turning further away from level
    return x


def fly(x0, period_s, seconds, dp=(0, 0, 0, 0), velocity=False, climb_ref=-0.5):
    plant = Plant(VEHICLE, period_s, x0, np.asarray(dp))
    reg = LevelRegulator(VEHICLE, period_s)
    dr = DeadReckoning(VEHICLE, young_s=1.0)
    dr.measured(x0[3:6], 0.0)
    u = reg.u_eq.copy()
    out = []
    for k in range(round(seconds / period_s)):
        x = plant.x
        dr.propagate(k * period_s, x[6:10], u)
        inp = RegulatorInput(x[6:10], x[10:13], dr.velocity_enu if velocity else None, x[5],
                             dr.displacement_enu if velocity else None)
        u = reg.command(inp, climb_ref)
        assert np.all(np.isfinite(u)) and np.all(u >= VEHICLE.input_min - 1e-12) \
            and np.all(u <= VEHICLE.input_max + 1e-12)
        step = plant.step(u)
        out.append(((k + 1) * period_s, step.x.copy()))
        if step.event is not None:
            break
    return out


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0), (1, 1, 0), (-1, 0.3, 0)])
@pytest.mark.parametrize("period_s", [0.02, 0.005])
def test_levels_from_60_deg_at_3_rad_s_within_half_a_second(axis, period_s):
    out = fly(tilted_state(60, 3.0, axis), period_s, 1.5)
    at = [x for t, x in out if t >= 0.5 - 1e-9]
    tilt = [math.degrees(tilt_rad(x[6:10])) for x in at]
    rates = [np.linalg.norm(x[10:13]) for x in at]
    assert tilt[0] < 5.0 and rates[0] < 1.0, (tilt[0], rates[0])
    assert max(tilt) < 5.0 and max(rates[10:]) < 0.5     # and it stays level


@pytest.mark.parametrize("dp", [(0, 0, 0, 0), FIG5_DP])
def test_descends_and_touches_down_upright_with_velocity_and_a_com_offset(dp):
    out = fly(tilted_state(15, 1.0, height_m=1.0, v=(1.0, 0.5, 0)), 0.02, 6.0, dp=dp,
              velocity=True)
    t, x = out[-1]
    assert x[2] < 0.0                                      # reached the ground
    assert math.degrees(tilt_rad(x[6:10])) < 5.0
    assert -x[5] <= 0.7 and np.hypot(x[3], x[4]) < 0.5, x[3:6]


def test_without_horizontal_velocity_the_feedback_has_no_velocity_term():
    reg = LevelRegulator(VEHICLE, 0.02)
    q = tilted_state(0, 0)[6:10]
    a = reg.command(RegulatorInput(q, np.zeros(3), None, 0.0))
    b = reg.command(RegulatorInput(q, np.zeros(3), np.array([3.0, -2.0, 0.0]), 0.0))
    np.testing.assert_allclose(a, reg.u_eq, atol=1e-12)   # level, still: hover input
    assert np.ptp(b) > 1e-3                                 # velocity known: it brakes


def test_hover_input_solves_the_dynamics_and_level_at_rest_is_symmetric():
    u_eq, a, b = hover_linearisation(VEHICLE)
    np.testing.assert_allclose(u_eq, VEHICLE.hover_input, rtol=1e-9)  # CoM at the centre
    # a finite-difference check of one column of B (climb acceleration per rotor input)
    from flightctl.model import continuous_dynamics, hover_state
    f = continuous_dynamics(VEHICLE)
    x = hover_state([0, 0, 0])
    h = 1e-6
    e0 = np.array(f(x, u_eq + [h, 0, 0, 0], VEHICLE.nominal_params)).ravel()
    e1 = np.array(f(x, u_eq - [h, 0, 0, 0], VEHICLE.nominal_params)).ravel()
    np.testing.assert_allclose((e0 - e1) / (2 * h), b[:, 0], rtol=1e-6, atol=1e-9)


def test_discrete_riccati_matches_scipy_where_scipy_converges():
    import scipy.linalg
    rng = np.random.default_rng(1)
    a = np.eye(4) + 0.05 * rng.normal(size=(4, 4))
    b = rng.normal(size=(4, 2))
    q, r = np.eye(4), np.eye(2)
    np.testing.assert_allclose(discrete_riccati(a, b, q, r),
                               scipy.linalg.solve_discrete_are(a, b, q, r), rtol=1e-7)


def test_split_attitude_recovers_yaw_and_tilt():
    yaw, tilt = 1.1, 0.4
    qz = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    qt = np.array([math.cos(tilt / 2), math.sin(tilt / 2), 0, 0])
    from hw_interface.frames import quat_multiply
    psi, q_tilt = split_attitude(quat_multiply(qz, qt))
    assert psi == pytest.approx(yaw)
    np.testing.assert_allclose(q_tilt, qt, atol=1e-12)
    assert tilt_rad(quat_multiply(qz, qt)) == pytest.approx(tilt)


def test_saturation_keeps_the_torque_and_the_range():
    reg = LevelRegulator(VEHICLE, 0.02)
    wanted = np.array([1.3, 1.0, 0.4, 1.0])           # too much collective for this torque
    u = reg.saturate(wanted)
    assert np.all(u <= reg.u_max + 1e-12) and np.all(u >= reg.u_min - 1e-12)
    np.testing.assert_allclose(u - u.mean(), wanted - wanted.mean(), atol=1e-12)
    wider = np.array([1.5, 1.0, 0.2, 1.0])            # no collective fits: scaled, same ratios
    u = reg.saturate(wider)
    d_in, d_out = wider - wider.mean(), u - u.mean()
    np.testing.assert_allclose(d_out / np.max(np.abs(d_out)), d_in / np.max(np.abs(d_in)),
                               atol=1e-12)
    assert np.max(u) == pytest.approx(reg.u_max) or np.min(u) == pytest.approx(reg.u_min)


def test_dead_reckoning_integrates_the_tilted_thrust_then_forgets_the_absolute_value():
    dr = DeadReckoning(VEHICLE, young_s=0.5)
    dr.measured([1.0, 0.0, 0.0], 0.0)
    level = np.array([1.0, 0, 0, 0])
    u = np.full(4, VEHICLE.hover_input)
    for k in range(1, 26):
        dr.propagate(0.02 * k, level, u)
    np.testing.assert_allclose(dr.velocity_enu, [1.0, 0.0], atol=1e-12)   # level: coasting
    assert dr.displacement_enu[0] == pytest.approx(0.5)
    th = math.radians(5)
    pitched = np.array([math.cos(th / 2), 0, math.sin(th / 2), 0])       # thrust towards +x
    for k in range(26, 31):
        dr.propagate(0.02 * k, pitched, u)
    # past young_s the absolute velocity is dropped, then only the change is integrated
    # (the step that crosses it starts from zero): hover thrust tilted by 5 deg for 0.1 s,
    # less half a step (the step the attitude changed in takes the mean thrust axis)
    assert dr.velocity_enu[0] == pytest.approx(9.81 * math.sin(th) * 0.09, rel=1e-6)


def test_freshest_state_prefers_odometry_then_attitude_then_nothing():
    fs = FreshestState(VEHICLE, fresh_s=0.05, velocity_young_s=1.0)
    x = tilted_state(10, 0.2)
    q_ap = tilted_state(20, 0.0)[6:10]
    fs.odometry_valid(x, 0.03)
    fs.attitude_received(q_ap, np.zeros(3), 0.03)       # read in the same poll
    fs.height_received(1.2, -0.3, 0.03)
    inp = fs.regulator_input(0.045)
    np.testing.assert_allclose(inp.q_enu_flu, x[6:10])  # the odometry's, while it comes
    assert inp.climb_m_s == -0.3                       # the autopilot's climb rate first
    fs.attitude_received(q_ap, np.zeros(3), 0.04)       # the odometry did not come again:
    np.testing.assert_allclose(fs.regulator_input(0.045).q_enu_flu, q_ap)  # the newer one
    assert fs.regulator_input(0.045, odometry_ok=False).q_enu_flu is not None
    np.testing.assert_allclose(fs.regulator_input(0.08).q_enu_flu, q_ap)   # odometry stale
    assert fs.regulator_input(0.2) is None             # nothing fresh: no command at all
    assert fs.attitude_source(0.2) is None


def test_the_dead_reckoning_integrates_each_period_under_the_command_that_acted_in_it():
    fs = FreshestState(VEHICLE, fresh_s=0.05, velocity_young_s=1.0)
    x = tilted_state(20, 0.0)
    fs.odometry_valid(x, 0.0)
    off, full = np.zeros(4), np.full(4, VEHICLE.input_max)
    fs.propagate(0.0, off, odometry_ok=False)          # sent at 0: rotors off until 0.02
    fs.attitude_received(x[6:10], np.zeros(3), 0.02)
    fs.propagate(0.02, full, odometry_ok=False)        # sent at 0.02: acts from then on
    np.testing.assert_allclose(fs.velocity.velocity_enu, x[3:5], atol=1e-12)
    fs.attitude_received(x[6:10], np.zeros(3), 0.04)
    fs.propagate(0.04, off, odometry_ok=False)
    thrust_n = VEHICLE.thrust_coefficient * VEHICLE.input_scale_rad2_s2 * 4 * VEHICLE.input_max
    dv = np.linalg.norm(fs.velocity.velocity_enu - x[3:5])
    assert dv == pytest.approx(thrust_n / VEHICLE.mass_kg * math.sin(math.radians(20)) * 0.02,
                               rel=1e-9)


def fly_delayed(delay_s, period_s=0.02, plant_step_s=0.005, seconds=8.0, seed=0):
    """The 50 Hz regulator on a 5 ms plant, its command acting `delay_s` after the sample it
    was computed from, on IMU- and baro-like noise (as the service flies it on the
    autopilot's ATTITUDE_QUATERNION and VFR_HUD); the plant's truth at touchdown."""
    rng = np.random.default_rng(seed)
    plant = Plant(VEHICLE, plant_step_s, tilted_state(0, 0, height_m=2.0))
    reg = LevelRegulator(VEHICLE, period_s)
    per, lag = round(period_s / plant_step_s), round(delay_s / plant_step_s)
    pending, u = [], reg.u_eq.copy()
    for n in range(round(seconds / plant_step_s)):
        if n % per == 0:
            x = plant.x
            q = x[6:10] + rng.normal(0, 0.0025, 4)
            inp = RegulatorInput(q / np.linalg.norm(q), x[10:13] + rng.normal(0, 0.02, 3),
                                 None, x[5] + rng.normal(0, 0.05))
            pending.append((n + lag, reg.command(inp, -0.5)))
        while pending and pending[0][0] <= n:
            u = pending.pop(0)[1]
        if plant.step(u).event is not None:
            return plant.x
    raise AssertionError("no touchdown")


@pytest.mark.parametrize("delay_ms", [0, 10, 20, 35])
def test_descends_at_the_set_rate_with_up_to_35_ms_of_command_delay(delay_ms):
    # the service's command acts 5-25 ms after the autopilot sampled the attitude; with
    # the first gains (R = I) one period (20 ms) made the rate loop chatter between the
    # rotor limits and the descent sink at 1 m/s (aperture touchdowns at 1.01-1.06 m/s)
    x = fly_delayed(delay_ms * 1e-3)
    assert -x[5] == pytest.approx(0.5, abs=0.1), x[3:6]
    assert math.degrees(tilt_rad(x[6:10])) < 5.0 and np.hypot(x[3], x[4]) < 0.2


@pytest.mark.parametrize("lean_deg, sign", [(41.0, -1.0), (-35.0, 1.0)],
                         ids=["leaning-towards-the-motion", "leaning-against-it"])
def test_the_brake_collective_is_the_lp_extreme_at_the_same_roll_and_pitch_torque(lean_deg,
                                                                                  sign):
    # second route: scipy's LP over the four rotor inputs, the roll and pitch torque of the
    # LQR's command held, the collective minimised (leaning towards the motion) or
    # maximised (leaning against it)
    import scipy.optimize

    from flightctl.model import allocation_matrix
    reg = LevelRegulator(VEHICLE, 0.02)
    a = math.radians(lean_deg)
    q = np.array([math.cos(a / 2), 0.0, math.sin(a / 2), 0.0])  # pitched about y: along +x
    u = np.array([1.0, 0.5, 0.2, 0.6]) * VEHICLE.input_max
    shaped = reg.brake_collective(u, q, np.array([1.6, 0.0]))
    t = allocation_matrix(VEHICLE)
    lp = scipy.optimize.linprog(-sign * np.ones(4),
                                A_eq=t[1:3], b_eq=t[1:3] @ u,
                                bounds=[(VEHICLE.input_min, VEHICLE.input_max)] * 4)
    assert lp.success
    np.testing.assert_allclose(t[1:3] @ shaped, t[1:3] @ u, atol=1e-9)   # the torque kept
    assert np.all(shaped >= VEHICLE.input_min) and np.all(shaped <= VEHICLE.input_max)
    assert np.sum(shaped) == pytest.approx(np.sum(lp.x), abs=1e-9)
    assert sign * (np.sum(shaped) - np.sum(u)) > 0.1                     # and it moved
    # level, or with no velocity: the LQR's command as it is
    np.testing.assert_array_equal(reg.brake_collective(u, np.array([1.0, 0, 0, 0]),
                                                       np.array([1.6, 0.0])), u)
    np.testing.assert_array_equal(reg.brake_collective(u, q, np.zeros(2)), u)
