"""Plausibility limits from the vehicle's physics (flightctl/service/plausibility.py),
checked against figures worked out here from the vehicle's parameters by hand; the
config may narrow them, never widen them; the gate rejects an estimate that cannot follow
the last accepted one, and such a rejection moves nothing."""

import math

import numpy as np
import pytest

from flightctl import load_scenario
from flightctl.config import ConfigError
from flightctl.model import hover_state
from flightctl.service.config import EstimateConfig
from flightctl.service.plausibility import physical_limits, plausibility_for
from hw_interface._mavlink import mavlink
from hw_interface.odometry import OdometryFilter, Rejected, RejectReason, encode_odometry


@pytest.fixture(scope="module")
def iris():
    return load_scenario("track-A").vehicle


def test_limits_of_the_iris_worked_out_by_hand(iris):
    w_max = iris.rotor_speed_max_rad_s
    f_rotor = iris.thrust_coefficient * w_max**2                 # one rotor at full speed
    assert iris.rotor_speed_min_rad_s == 0.0 and iris.mass_robot_kg == pytest.approx(1.535)
    accel = 4 * f_rotor / iris.mass_robot_kg + iris.gravity_m_s2
    # '+' layout: roll torque is one side arm at full thrust, the opposite one off
    roll = iris.arm_length_m * f_rotor / iris.inertia_kg_m2[0]
    yaw = iris.moment_ratio_m * 2 * f_rotor / iris.inertia_kg_m2[2]
    assert roll > yaw
    lim = physical_limits(iris, overshoot_s=0.5, gyro_full_scale_rad_s=100.0)
    assert lim.acceleration_max_m_s2 == pytest.approx(accel, rel=1e-12)
    assert lim.angular_acceleration_max_rad_s2 == pytest.approx(roll, rel=1e-12)
    assert lim.speed_max_m_s == pytest.approx(math.hypot(5.0, 3.0) + 0.5 * accel, rel=1e-12)
    assert lim.angular_rate_max_rad_s == pytest.approx(0.5 * roll, rel=1e-12)
    assert physical_limits(iris, 1.0, 34.9).angular_rate_max_rad_s == 34.9  # gyro's range
    Ixx, _, Izz = iris.inertia_kg_m2
    assert lim.gyroscopic_factor == pytest.approx((Izz - Ixx) / Ixx)


def test_the_config_narrows_the_limits_and_may_not_widen_them(iris):
    phys = physical_limits(iris, 1.0, 34.9)
    narrow = plausibility_for(EstimateConfig(speed_max_m_s=10.0, acceleration_max_m_s2=15.0),
                              iris)
    assert narrow.speed_max_m_s == 10.0 and narrow.acceleration_max_m_s2 == 15.0
    assert narrow.angular_rate_max_rad_s == phys.angular_rate_max_rad_s
    for key, value in (("speed_max_m_s", 100.0), ("angular_rate_max_rad_s", 40.0),
                       ("acceleration_max_m_s2", 50.0),
                       ("angular_acceleration_max_rad_s2", 500.0)):
        with pytest.raises(ConfigError, match=rf"estimate\.{key}: expected at most the "
                                              "vehicle's physical limit"):
            plausibility_for(EstimateConfig(**{key: value}), iris)


def _wire(msg):
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(sender)))


def _odometry(t_s, x, reset_counter=0):
    return _wire(encode_odometry(mavlink.MAVLink(None), t_s, x, reset_counter=reset_counter))


@pytest.mark.parametrize("part, change", [
    ("position", (slice(0, 3), [1.0, 0.0, 0.0])),           # 1 m in 5 ms: 200 m/s
    ("velocity", (slice(3, 6), [0.0, 0.0, 1.5])),           # 1.5 m/s in 5 ms: 300 m/s^2
    ("rate", (slice(10, 13), [3.0, 0.0, 0.0])),             # 3 rad/s in 5 ms
    ("attitude", (slice(6, 10), [0.0, 0.0, 0.0, 1.0])),     # 180 deg of yaw in 5 ms
])
def test_an_estimate_that_cannot_follow_the_last_is_rejected_and_moves_nothing(
        iris, part, change):
    gate = OdometryFilter(1, plausibility=plausibility_for(EstimateConfig(), iris))
    x = hover_state([0.0, 0.0, 1.0])
    for k in range(3):
        assert not isinstance(gate.process(_odometry(1.0 + 0.005 * k, x), 0.005 * k),
                              Rejected)
    bad = x.copy()
    where, delta = change
    bad[where] = bad[where] + np.array(delta) if part != "attitude" else delta
    res = gate.process(_odometry(1.015, bad), 0.015)
    assert isinstance(res, Rejected) and res.reason is RejectReason.IMPLAUSIBLE, res
    assert part.split()[0] in res.detail or "moved" in res.detail or "turned" in res.detail
    assert gate.last_accepted_time_s == pytest.approx(1.010)            # nothing moved
    # the genuine stream goes on; the same state is fine once it could have got there
    assert not isinstance(gate.process(_odometry(1.020, x), 0.020), Rejected)
    # an estimator reset (the old stream ends): the new base once confirmed
    # (RESET_CONFIRM_S), whatever its step from the last estimate
    reset = [gate.process(_odometry(1.025 + 0.005 * k, bad, reset_counter=1),
                          0.025 + 0.00505 * k) for k in range(12)]
    first = next(k for k, r in enumerate(reset) if not isinstance(r, Rejected))
    assert all(r.reason is RejectReason.RESET_UNCONFIRMED for r in reset[:first])
    assert reset[first].new_time_base and first == 7


def test_within_the_limits_a_hard_manoeuvre_passes(iris):
    """At 90 % of the acceleration and angular acceleration limits, no rejection."""
    lim = physical_limits(iris, 1.0, 34.9)
    gate = OdometryFilter(1, plausibility=plausibility_for(EstimateConfig(), iris))
    x = hover_state([0.0, 0.0, 1.0])
    dt = 0.005
    for k in range(200):
        t = k * dt
        x[3] = 0.9 * lim.acceleration_max_m_s2 * min(t, 0.2)          # m/s, then constant
        x[0] += x[3] * dt
        alpha = 0.9 * lim.angular_acceleration_max_rad_s2     # rad/s^2 for 0.3 s
        x[10] = alpha * min(t, 0.3)
        angle = 0.5 * alpha * min(t, 0.3) ** 2 + alpha * 0.3 * max(t - 0.3, 0.0)
        x[6:10] = [math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0]
        res = gate.process(_odometry(1.0 + t, x), t)
        assert not isinstance(res, Rejected), (k, res)
