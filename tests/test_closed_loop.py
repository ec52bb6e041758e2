"""Closed-loop SITL flights: results checked against metrics recomputed here from the log."""

import numpy as np
import pytest

from flightctl import make_controller
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly


def _waypoint_reference(waypoints, speed, t):
    """Constant-speed linear interpolation of the waypoints, by arc length."""
    wp = np.asarray(waypoints, float)
    s_nodes = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))]
    s = np.clip(speed * np.asarray(t), 0.0, s_nodes[-1])
    return np.stack([np.interp(s, s_nodes, wp[:, j]) for j in range(3)], axis=1)


def _band_violated(aperture, r, tolerance_m=1e-3):
    """(37) checked by hand; the MPC plans on the bound, the plant lands ~1e-8 m from it, so
    the same 1 mm as the plant's check (documented in Aperture.violated)."""
    ap = aperture
    over = ((r[:, 0] >= ap.x_range[0]) & (r[:, 0] <= ap.x_range[1])
            & (r[:, 1] >= ap.y_range[0]) & (r[:, 1] <= ap.y_range[1]))
    return over & (np.abs(r[:, 2] - ap.center_z) > ap.half_height + tolerance_m), over


def test_nominal_track_a_with_mpc():
    sc = load_scenario("track-A")
    res = fly(sc, make_controller("mpc", sc))
    assert res.success, res.failure_reason
    steps = int(round(sc.duration_s / sc.controller.dt_s))
    assert len(res.t) == steps and res.solver_failures == 0
    ref = _waypoint_reference(sc.waypoints, sc.speed_m_s, res.t)
    rmse = np.sqrt(np.mean(np.sum((res.r - ref) ** 2, axis=1)))
    assert rmse <= 0.15
    assert res.rmse_to_reference_m == pytest.approx(rmse, rel=1e-9)
    # It really flew the track: it ends near the last waypoint and visited the corners.
    assert np.linalg.norm(res.r[-1] - sc.waypoints[-1]) < 0.1
    for corner in sc.waypoints[1:-1]:
        assert np.min(np.linalg.norm(res.r - corner, axis=1)) < 0.3
    assert np.all(res.u >= sc.vehicle.input_min) and np.all(res.u <= sc.vehicle.input_max)
    assert np.allclose(np.linalg.norm(res.x[:, 6:10], axis=1), 1.0, atol=1e-12)


def test_nominal_aperture_with_mpc():
    sc = load_scenario("aperture")
    res = fly(sc, make_controller("mpc", sc))
    assert res.success, res.failure_reason
    assert res.failure_reason is None and res.solver_failures == 0
    violated, over = _band_violated(sc.aperture, res.r)
    assert over.any() and not violated.any()
    # t_pass: the first logged time beyond the far edge of the footprint.
    beyond = res.r[:, 0] > sc.aperture.x_range[1]
    assert res.t_pass is not None and res.t_pass == res.t[np.argmax(beyond)]
    assert 0.3 < res.t_pass < sc.duration_s
    assert np.all(res.r[:, 2] > 0.0)


def test_aperture_with_a_large_payload_change_fails_with_the_plant_event():
    # +1.5 kg of payload (true mass 3.2 kg, more than the rotors can hold up at full speed:
    # 4 * 5.86e-6 * 1100^2 N = 28.4 N < 3.2 kg * 9.81 m/s^2 = 31.4 N) just before the gap.
    sc = load_scenario("aperture")
    v = sc.vehicle
    dp = [0.0, 0.0, 0.0, 1.5]
    max_thrust = 4 * v.thrust_coefficient * v.rotor_speed_max_rad_s**2
    assert max_thrust < (v.mass_kg + dp[3]) * v.gravity_m_s2
    res = fly(sc, make_controller("mpc", sc), dp=dp, dp_at_s=0.56)
    assert not res.success
    # the ground contact ends it; the fall's vertical speed reaches about the limit (3 m/s +
    # 0.2 tolerance) just before (at the aperture's 51 deg tilt 3.17 m/s, at 45 deg 3.3)
    assert res.failure_reason in ("ground_collision", "envelope_speed_vertical")
    assert res.x[-1, 5] < -3.0
    assert res.envelope["envelope_violations"]["ground"] == 1
    assert res.envelope["min_height_m"] < 0.0
    assert len(res.t) < int(round(sc.duration_s / sc.controller.dt_s))  # stopped early
    # The last logged state, one period before the impact, is low and sinking.
    assert res.r[-1, 2] < 0.5 and res.x[-1, 5] < -1.0
    assert res.dp == dp and res.dp_at_s == 0.56


def test_aperture_stops_on_a_qp_failure_when_strict():
    # Footnote 8 (strict: the paper's semantics): in the aperture scenario one failed QP
    # ends the run. Not strict, the plant judges (test_envelope.py).
    sc = load_scenario("aperture")
    ctl = make_controller("mpc", sc, strict=True)
    fail_after = 10

    def on_cycle(t, x, u, controller):
        if len(seen) == fail_after:
            controller.rti.solver.qp.settings.max_iter = 1
        seen.append(t)

    seen = []
    res = fly(sc, ctl, on_cycle=on_cycle)
    assert not res.success
    assert res.failure_reason == "solver_failed:max_iter_reached"
    assert len(res.t) == fail_after + 2 and res.solver_failures == 1
