"""The ground contact, the flight phases and setpoint decoding, each on its own.

Independent checks: free fall and a constant-thrust climb against their closed forms,
Coulomb friction against v0 / (mu g), reference velocities against finite differences of
the reference positions, NED numbers written out by hand against the decoder's ENU."""

import dataclasses
import math

import numpy as np
import pytest

from flightctl import load_scenario
from flightctl.config import Box
from flightctl.model import hover_state
from flightctl.service.config import PhaseConfig
from flightctl.service.phases import (
    FlightPhases,
    Phase,
    PhaseCause,
    PhaseRequest,
    Setpoint,
    Waypoint,
    ground_state,
    yaw_of,
)
from hw_interface._mavlink import mavlink
from hw_interface.setpoint import SetpointRejected, decode_setpoint
from sitl.plant import Plant, PlantEvent

M = mavlink
G = 9.81
DT = 0.005


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("track-A")


def _plant(scenario, x0):
    v = scenario.vehicle
    return Plant(v, DT, x0, floor_z_m=0.0, ground=v.ground)


def _at(z, vx=0.0):
    x = hover_state(np.array([0.0, 0.0, z]))
    x[3] = vx
    return x


# -- the ground -----------------------------------------------------------------------------
@pytest.mark.parametrize("height_m, landed", [(0.02, True), (0.5, False)])
def test_a_drop_touches_down_at_the_free_fall_speed_and_is_judged_by_the_limit(
        scenario, height_m, landed):
    plant = _plant(scenario, _at(height_m))
    for _ in range(400):
        step = plant.step(np.zeros(4))
        if step.event is not None:
            break
    td = plant.touchdowns[0]
    expected = math.sqrt(2 * G * height_m)   # closed form; contact found within one step
    assert abs(td.vertical_speed_m_s - expected) <= G * DT + 1e-9
    assert td.landed is landed
    assert step.event is (PlantEvent.TOUCHDOWN if landed else PlantEvent.GROUND_COLLISION)
    assert plant.x[2] == 0.0 and plant.x[5] == 0.0      # restitution 0: no bounce


def test_a_descent_touches_down_once_wherever_its_last_step_ends_above_the_floor(scenario):
    """A steady 0.5 m/s descent started at 100 heights spread over one step's fall (2.5 mm):
    the last airborne step ends anywhere from 0 to 2.5 mm above the floor, and every one
    must be a touchdown. The contact used to count as one only if the step before it
    ended more than 0.1 mm up: 1 landing in 25 here (1 in 100 at the service's 20 ms
    step) sat on the ground with no touchdown to disarm on, airborne for ever to the
    judge (the fault tables' `timeout`)."""
    v = scenario.vehicle
    fall_m = 0.5 * DT
    for k in range(100):
        x0 = _at(0.05 + fall_m * k / 100)
        x0[5] = -0.5
        plant = _plant(scenario, x0)
        events = [plant.step(np.full(4, v.hover_input)).event for _ in range(60)]
        assert plant.on_ground, k
        assert events.count(PlantEvent.TOUCHDOWN) == 1 and len(plant.touchdowns) == 1, k
        assert plant.touchdowns[0].landed
        assert abs(plant.touchdowns[0].vertical_speed_m_s - 0.5) < 0.01


def test_resting_stays_put_and_a_thrust_above_the_weight_lifts_off(scenario):
    v = scenario.vehicle
    plant = _plant(scenario, _at(0.0))
    for _ in range(200):
        assert plant.step(np.full(4, 0.5 * v.hover_input)).event is None
    np.testing.assert_allclose(plant.x[0:6], np.zeros(6), atol=1e-12)
    assert plant.on_ground
    u = 1.2 * v.hover_input                 # thrust 1.2 m g: a = 0.2 g upwards
    t = 0.5
    for _ in range(int(round(t / DT))):
        plant.step(np.full(4, u))
    assert not plant.on_ground
    # the thrust is 1.2 m g up to the first-order rotor model's exactness (none here)
    np.testing.assert_allclose(plant.x[2], 0.5 * 0.2 * G * t**2, rtol=1e-6)


def test_coulomb_friction_stops_a_sliding_vehicle_after_v0_over_mu_g(scenario):
    mu = scenario.vehicle.ground.friction
    plant = _plant(scenario, _at(0.0, vx=1.0))
    steps = 0
    while plant.x[3] > 0 and steps < 10000:
        plant.step(np.zeros(4))
        steps += 1
    assert abs(steps * DT - 1.0 / (mu * G)) <= DT + 1e-9
    assert plant.x[3] == 0.0


# -- the phase machine ----------------------------------------------------------------------
def _phases(scenario, **cfg):
    return FlightPhases(PhaseConfig(**cfg), scenario, scenario.vehicle.hover_input)


def _airborne(scenario, phases, t=0.0):
    x = hover_state(scenario.start)
    phases.arm(x, t)
    return x


def test_armed_in_the_air_flies_the_scenario_from_arming_exactly(scenario):
    ph = _phases(scenario)
    _airborne(scenario, ph)
    assert ph.phase is Phase.MISSION
    t = np.linspace(0, 14, 71)
    for a, b in zip(ph.reference(t), scenario.reference(t), strict=True):
        np.testing.assert_array_equal(a, b)
    assert ph.stage_floor(t) is None          # the envelope's floor row is unchanged


def test_takeoff_climbs_at_the_bounded_rate_and_holds_only_once_up(scenario):
    ph = _phases(scenario, climb_m_s=0.5, acceleration_m_s2=1.0)
    x = ground_state(scenario)
    ph.arm(x, 0.0)
    assert ph.phase is Phase.IDLE and ph.idle_input == [0.1 * scenario.vehicle.hover_input] * 4
    assert ph.request(PhaseRequest.MISSION, 0.1, x).reason == "not holding (idle)"
    assert ph.request(PhaseRequest.TAKEOFF, 0.2, x, height_m=1.5) is None
    assert ph.phase is Phase.TAKEOFF and ph.reinitialise
    t = np.arange(0.2, 6.0, 0.001)
    pos, vel, _ = ph.reference(t)
    assert np.max(vel[:, 2]) <= 0.5 + 1e-12
    np.testing.assert_allclose(np.gradient(pos[:, 2], t), vel[:, 2], atol=2e-3)
    assert pos[-1, 2] == pytest.approx(1.5)
    floor = ph.stage_floor(t)
    assert np.all(floor <= pos[:, 2] + 1e-12) and np.all(floor <= 0.3 + 1e-12)
    ph.advance(10.0, x, None)                 # the reference is up, the vehicle is not
    assert ph.phase is Phase.TAKEOFF
    up = hover_state(np.array([0.0, 0.0, 1.49]))
    ph.advance(10.0, up, None)
    assert ph.phase is Phase.HOLD
    np.testing.assert_allclose(ph.reference(np.array([20.0]))[0][0], [0, 0, 1.5])
    assert ph.transitions[-1].cause is PhaseCause.HEIGHT_REACHED


def test_a_failsafe_recovery_holds_or_lands_where_the_vehicle_is(scenario):
    """Recovered from LEVEL in the MISSION at 3 s, 0.12 m up (below the 0.3 m floor margin), yawed
    0.5 rad: HOLD at (x, y) and the floor margin with that yaw, not the mission's point;
    with auto_sortie the hold ends in a landing, never in the mission again."""
    ph = _phases(scenario, auto_sortie=True, auto_hold_s=2.0)
    _airborne(scenario, ph)
    x = hover_state(np.array([1.5, -0.4, 0.12]))
    x[6:10] = [math.cos(0.25), 0.0, 0.0, math.sin(0.25)]
    ph.failsafe_recovered(3.0, x, descending=False)
    assert ph.phase is Phase.HOLD and ph.transitions[-1].cause is PhaseCause.FAILSAFE_RECOVERED
    pos, vel, q = ph.reference(np.array([3.0, 4.9]))
    # from where the vehicle is (no jump) up to the margin, then held there
    np.testing.assert_allclose(pos, [[1.5, -0.4, 0.12], [1.5, -0.4, 0.3]], atol=1e-12)
    np.testing.assert_array_equal(vel, 0.0)
    assert yaw_of(q[1]) == pytest.approx(0.5)
    ph.advance(4.9, x, None)
    assert ph.phase is Phase.HOLD
    ph.advance(5.0, x, None)
    assert ph.phase is Phase.LAND
    # in the landing: land on from where the vehicle is now
    x2 = hover_state(np.array([2.0, 0.0, 0.8]))
    ph.failsafe_recovered(6.0, x2, descending=False)
    assert ph.phase is Phase.LAND
    pos = ph.reference(np.array([6.0, 30.0]))[0]
    np.testing.assert_allclose(pos[0], [2.0, 0.0, 0.8], atol=1e-12)
    np.testing.assert_allclose(pos[1, :2], [2.0, 0.0], atol=1e-12)
    assert pos[1, 2] < 0.0                     # the landing reference ends below the floor
    # recovered in the failsafe's descent, 6 cm up: land on from there (a hold at the
    # floor margin was a full-thrust hop), in the mission too
    ph = _phases(scenario)
    _airborne(scenario, ph)
    ph.failsafe_recovered(4.6, hover_state(np.array([1.4, 0.0, 0.06])), descending=True)
    assert ph.phase is Phase.LAND and ph.transitions[-1].cause is PhaseCause.FAILSAFE_RECOVERED
    pos, vel, _ = ph.reference(np.array([4.6, 4.7]))
    np.testing.assert_allclose(pos[0], [1.4, 0.0, 0.06], atol=1e-12)
    assert np.all(vel[:, 2] <= 0.0) and pos[1, 2] < 0.06
    # on the ground nothing flies: nothing to hold
    ph = _phases(scenario)
    ph.arm(ground_state(scenario), 0.0)
    ph.failsafe_recovered(1.0, ground_state(scenario), descending=True)
    assert ph.phase is Phase.IDLE


def test_a_recovery_hold_stays_inside_the_ceiling_and_geofence(scenario):
    env = dataclasses.replace(scenario.envelope, ceiling_z_m=2.0,
                              geofence=Box(x_range_m=(-1.0, 1.0), y_range_m=(-1.0, 1.0),
                                           z_range_m=(0.0, 5.0)))
    ph = FlightPhases(PhaseConfig(), dataclasses.replace(scenario, envelope=env),
                      scenario.vehicle.hover_input)
    _airborne(scenario, ph)
    ph.failsafe_recovered(2.0, hover_state(np.array([1.7, -3.0, 2.6])), descending=False)
    pos = ph.reference(np.array([2.0, 9.0]))[0]     # from the vehicle, moved inside
    np.testing.assert_allclose(pos, [[1.7, -3.0, 2.6], [1.0, -1.0, 2.0]])


def test_a_hold_command_holds_where_the_vehicle_is_inside_the_envelope(scenario):
    """A hold command holds at the estimate, but (as a recovery hold) never below the floor
    margin, above the ceiling or outside the geofence: below the margin the plan's floor
    row would hold the vehicle up anyway and the reference must not pull against it."""
    env = dataclasses.replace(scenario.envelope, ceiling_z_m=2.0,
                              geofence=Box(x_range_m=(-1.0, 1.0), y_range_m=(-1.0, 1.0),
                                           z_range_m=(0.0, 5.0)))
    fenced = dataclasses.replace(scenario, envelope=env)
    margin_z = env.floor_z_m + env.floor_margin_m
    for where, held in (([0.5, 0.2, 1.2], [0.5, 0.2, 1.2]),          # inside: where it is
                        ([0.5, 0.2, 0.1], [0.5, 0.2, margin_z]),     # below the floor margin
                        ([1.7, -3.0, 2.6], [1.0, -1.0, 2.0])):      # outside fence, ceiling
        ph = _phases(fenced)
        _airborne(fenced, ph)
        assert ph.request(PhaseRequest.HOLD, 2.0, hover_state(np.array(where))) is None
        assert ph.phase is Phase.HOLD and ph.transitions[-1].cause is PhaseCause.HOLD_COMMAND
        pos, vel, _ = ph.reference(np.array([2.0, 9.0]))
        # outside the envelope the reference starts where the vehicle is and moves in
        np.testing.assert_allclose(pos, [where, held], atol=1e-12)
        np.testing.assert_array_equal(vel, 0.0)


def test_a_landing_aborted_below_the_floor_margin_climbs_back_without_a_jump(scenario):
    """NAV_LOITER_UNLIM in LAND 0.15 m up, sinking (the fourteenth session's hostile input):
    the reference climbs from the vehicle to the floor margin at most at climb_m_s and
    acceleration_m_s2, and the plan's floor follows it, so that every stage's floor row is
    met by the reference itself (a hold point at the margin made the first stages
    infeasible by 0.15 m: slacks and a full-thrust hop). Judged against the profile's
    own definition: finite differences of the sampled reference."""
    cfg = PhaseConfig()
    ph = _phases(scenario)
    _airborne(scenario, ph)
    assert ph.request(PhaseRequest.LAND, 1.0, hover_state(np.array([0.4, 0.2, 1.0]))) is None
    x = hover_state(np.array([0.4, 0.2, 0.15]))
    x[5] = -0.3
    assert ph.request(PhaseRequest.HOLD, 4.0, x) is None
    assert ph.phase is Phase.HOLD
    margin_z = scenario.envelope.floor_z_m + scenario.envelope.floor_margin_m
    t = 4.0 + np.arange(0, 200) * 0.01
    pos, vel, _ = ph.reference(t)
    np.testing.assert_allclose(pos[0], [0.4, 0.2, 0.15], atol=1e-12)
    np.testing.assert_allclose(pos[-1], [0.4, 0.2, margin_z], atol=1e-12)
    np.testing.assert_allclose(pos[:, :2], [[0.4, 0.2]] * len(t), atol=1e-12)
    assert np.all(np.diff(pos[:, 2]) >= 0.0)
    fd_speed = np.diff(pos[:, 2]) / 0.01
    assert fd_speed.max() <= cfg.climb_m_s + 1e-9
    assert np.abs(np.diff(fd_speed) / 0.01).max() <= cfg.acceleration_m_s2 * 1.01
    floor = ph.stage_floor(t)
    np.testing.assert_allclose(floor, np.minimum(margin_z, pos[:, 2]), atol=1e-12)
    assert np.all(pos[:, 2] >= floor - 1e-12)
    ph.advance(t[-1], hover_state(pos[-1]), None)
    assert ph.phase is Phase.HOLD and ph.stage_floor(t[-1:] + 1.0)[0] == margin_z


def test_a_takeoff_or_setpoint_outside_the_envelope_changes_nothing(scenario):
    env = dataclasses.replace(scenario.envelope, ceiling_z_m=3.0,
                              geofence=Box((-1.0, 3.0), (-1.0, 3.0), (-1.0, 3.0)))
    fenced = dataclasses.replace(scenario, envelope=env)
    ph = _phases(fenced)
    x = ground_state(fenced)
    ph.arm(x, 0.0)
    refusal = ph.request(PhaseRequest.TAKEOFF, 0.1, x, height_m=5.0)
    assert refusal.invalid and "ceiling" in refusal.reason and ph.phase is Phase.IDLE
    ph = _phases(fenced)
    _airborne(fenced, ph)
    ph.hold_here(1.0, PhaseCause.HOLD_COMMAND)
    before = ph.reference(np.array([2.0]))
    refusal = ph.setpoint(Setpoint(position_enu_m=np.array([5.0, 0.0, 1.0])), 1.5)
    assert refusal.invalid and refusal.reason == "outside the geofence"
    refusal = ph.setpoint(Setpoint(velocity_enu_m_s=np.array([0.0, 0.0, -2.5])), 1.5)
    assert "floor" in refusal.reason          # its extrapolation would dive below it
    # a jump of the reference: farther than max_setpoint_jump_m (1 m) from where it is now
    jump = before[0][0] + np.array([0.8, 0.8, 0.0])
    refusal = ph.setpoint(Setpoint(position_enu_m=jump), 1.5)
    assert refusal.invalid and refusal.reason.startswith("position 1.13 m from the reference")
    for rate in (20.0, -2.01):                # faster than the vehicle turns
        refusal = ph.setpoint(Setpoint(yaw_rate_enu_rad_s=rate), 1.5)
        assert refusal.invalid and refusal.reason == "yaw rate above 2 rad/s"
    assert ph.phase is Phase.HOLD
    for a, b in zip(ph.reference(np.array([2.0])), before, strict=True):
        np.testing.assert_array_equal(a, b)
    assert ph.setpoint(Setpoint(yaw_rate_enu_rad_s=-2.0), 1.6) is None   # at the limit
    assert ph.setpoint(Setpoint(position_enu_m=before[0][0] + [0.7, 0.7, 0.0]), 1.7) is None


def test_a_velocity_setpoint_is_extrapolated_and_a_lost_stream_holds_without_a_jump(
        scenario):
    ph = _phases(scenario, setpoint_timeout_s=0.5)
    _airborne(scenario, ph)
    sp = Setpoint(velocity_enu_m_s=np.array([0.4, -0.2, 0.1]), yaw_rate_enu_rad_s=0.3)
    assert ph.setpoint(sp, 2.0) is None and ph.phase is Phase.OFFBOARD
    t = np.arange(2.0, 2.45, 0.001)
    pos, vel, q = ph.reference(t)
    for axis in range(3):
        np.testing.assert_allclose(np.gradient(pos[:, axis], t), vel[:, axis], atol=1e-9)
    yaw = np.unwrap([yaw_of(qi) for qi in q])
    np.testing.assert_allclose(np.gradient(yaw, t), 0.3, atol=1e-6)
    last = ph.reference(np.array([2.5]))[0][0]
    ph.advance(2.49, hover_state(scenario.start), None)
    assert ph.phase is Phase.OFFBOARD
    ph.advance(2.5, hover_state(scenario.start), None)
    assert ph.phase is Phase.HOLD and ph.transitions[-1].cause is PhaseCause.SETPOINT_TIMEOUT
    np.testing.assert_allclose(ph.reference(np.array([9.0]))[0][0], last, atol=1e-12)


def test_touchdown_needs_low_height_speed_and_thrust_for_its_time(scenario):
    ph = _phases(scenario, touchdown_s=0.3)
    _airborne(scenario, ph)
    assert ph.request(PhaseRequest.LAND, 1.0, None) is None and ph.phase is Phase.LAND
    pos = ph.reference(np.arange(1.0, 30.0, 0.5))[0]
    assert pos[-1, 2] == pytest.approx(-0.5)         # ends below the floor
    ground = _at(0.0)
    hover = [scenario.vehicle.hover_input] * 4
    low = [0.3 * scenario.vehicle.hover_input] * 4
    for k in range(30):
        ph.advance(20.0 + 0.02 * k, ground, hover)   # thrust still at hover: not down
    assert ph.phase is Phase.LAND
    ph.advance(21.0, ground, low)
    ph.advance(21.28, ground, low)
    assert ph.phase is Phase.LAND
    ph.advance(21.3, ground, low)
    assert ph.phase is Phase.DISARMED and ph.disarm_requested
    assert ph.transitions[-1].cause is PhaseCause.TOUCHDOWN


def test_mission_start_only_at_the_start_and_custom_modes_distinct(scenario):
    ph = _phases(scenario)
    _airborne(scenario, ph)
    assert ph.setpoint(Setpoint(position_enu_m=np.array([0.5, 0.5, 1.2])), 1.0) is None
    refusal = ph.request(PhaseRequest.MISSION, 1.1, None)
    assert refusal is not None and "from the mission start" in refusal.reason
    assert ph.setpoint(Setpoint(position_enu_m=np.array(scenario.start)), 1.2) is None
    assert ph.request(PhaseRequest.MISSION, 1.3, None) is None
    assert ph.phase is Phase.MISSION
    np.testing.assert_allclose(ph.reference(np.array([1.3 + 2.0]))[0],
                               scenario.reference(np.array([2.0]))[0], atol=1e-12)
    assert len({p.custom_mode for p in Phase}) == len(Phase)


# -- SET_POSITION_TARGET_LOCAL_NED -------------------------------------------------------
def _msg(mask, frame=M.MAV_FRAME_LOCAL_NED, pos=(1.0, 2.0, -3.0), vel=(0.1, 0.2, 0.3),
         acc=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.5):
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = mav.set_position_target_local_ned_encode(0, 1, 191, frame, mask, *pos, *vel, *acc,
                                                   yaw, yaw_rate)
    return M.MAVLink(None).decode(bytearray(msg.pack(mav)))


ACC = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
       | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
VEL = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
       | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)


def test_setpoint_type_mask_and_ned_to_enu():
    sp = decode_setpoint(_msg(ACC))
    # NED (north 1, east 2, down -3) is ENU (east 2, north 1, up 3)
    np.testing.assert_allclose(sp.position_enu_m, [2.0, 1.0, 3.0])
    np.testing.assert_allclose(sp.velocity_enu_m_s, [0.2, 0.1, -0.3])
    assert sp.acceleration_enu_m_s2 is None
    assert sp.yaw_enu_rad == pytest.approx(math.pi / 2)   # facing north
    assert sp.yaw_rate_enu_rad_s == pytest.approx(-0.5)    # clockwise seen from above
    sp = decode_setpoint(_msg(ACC | VEL | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
                              yaw=math.pi / 2))
    assert sp.velocity_enu_m_s is None and sp.yaw_rate_enu_rad_s is None
    assert sp.yaw_enu_rad == pytest.approx(0.0, abs=1e-7)  # facing east


@pytest.mark.parametrize("mask, frame, words", [
    (ACC | M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.MAV_FRAME_LOCAL_NED, "partly masked"),
    (ACC | M.POSITION_TARGET_TYPEMASK_FORCE_SET, M.MAV_FRAME_LOCAL_NED, "FORCE_SET"),
    (ACC, M.MAV_FRAME_BODY_NED, "only MAV_FRAME_LOCAL_NED"),
    (0b111111111, M.MAV_FRAME_LOCAL_NED, "no position, velocity or acceleration"),
])
def test_setpoints_we_cannot_fly_as_sent_are_refused(mask, frame, words):
    with pytest.raises(SetpointRejected, match=words):
        decode_setpoint(_msg(mask, frame))


@pytest.mark.parametrize("field, bad", [
    ("pos", (float("nan"), 2.0, -3.0)), ("pos", (1.0, float("inf"), -3.0)),
    ("vel", (0.1, float("-inf"), 0.3)), ("yaw", float("nan")), ("yaw_rate", float("inf")),
])
def test_setpoints_with_non_finite_used_fields_are_refused(field, bad):
    with pytest.raises(SetpointRejected, match="not finite"):
        decode_setpoint(_msg(ACC, **{field: bad}))


def test_non_finite_values_in_masked_fields_are_ignored():
    nan3 = (float("nan"),) * 3
    sp = decode_setpoint(_msg(ACC | VEL | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                              | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
                              vel=nan3, acc=nan3, yaw=float("nan"), yaw_rate=float("inf")))
    np.testing.assert_allclose(sp.position_enu_m, [2.0, 1.0, 3.0])
    assert sp.velocity_enu_m_s is None and sp.yaw_enu_rad is None


# -- a trajectory sent as a whole -----------------------------------------------------------
def test_a_trajectory_passes_its_points_in_order_at_bounded_speed_then_holds(scenario):
    ph = _phases(scenario, acceleration_m_s2=1.0)
    _airborne(scenario, ph)
    ph.hold_here(0.0, PhaseCause.HOLD_COMMAND, hover_state(np.array([0.0, 0.0, 1.0])))
    pts = [Waypoint(np.array([1.0, 0.0, 1.0]), 0.5), Waypoint(np.array([1.0, 1.0, 1.5])),
           Waypoint(np.array([0.0, 0.0, 1.0]), 1.0, math.pi / 2)]
    assert ph.trajectory(pts, 1.0) is None and ph.phase is Phase.TRAJECTORY
    t = np.arange(1.0, 12.0, 0.001)
    pos, vel, q = ph.reference(t)
    for axis in range(3):
        np.testing.assert_allclose(np.gradient(pos[:, axis], t), vel[:, axis], atol=2e-3)
    speed = np.linalg.norm(vel, axis=1)
    assert speed.max() <= 1.0 + 1e-9
    k = 0
    for wp in pts:                           # each point reached, in order
        hit = np.nonzero(np.linalg.norm(pos[k:] - wp.position_enu_m, axis=1) < 1e-5)[0]
        assert len(hit), wp
        k += int(hit[0])
    assert yaw_of(q[-1]) == pytest.approx(math.pi / 2)
    end = float(t[k])
    ph.advance(end - 0.01, hover_state(scenario.start), None)
    assert ph.phase is Phase.TRAJECTORY
    ph.advance(end + 0.01, hover_state(scenario.start), None)
    assert ph.phase is Phase.HOLD and ph.transitions[-1].cause is PhaseCause.TRAJECTORY_DONE


def test_a_trajectory_leaving_the_fence_anywhere_is_refused_whole(scenario):
    env = dataclasses.replace(scenario.envelope,
                              geofence=Box((-1.0, 3.0), (-1.0, 3.0), (-1.0, 3.0)))
    fenced = dataclasses.replace(scenario, envelope=env)
    ph = _phases(fenced)
    _airborne(fenced, ph)
    ph.hold_here(0.0, PhaseCause.HOLD_COMMAND, hover_state(np.array([0.0, 0.0, 1.0])))
    pts = [Waypoint(np.array([1.0, 0.0, 1.0])), Waypoint(np.array([5.0, 0.0, 1.0]))]
    refusal = ph.trajectory(pts, 1.0)
    assert refusal.invalid and refusal.reason == "point 1: outside the geofence"
    assert ph.phase is Phase.HOLD
    # a straight leg between two points inside, through the floor margin: refused too
    pts = [Waypoint(np.array([2.0, 0.0, 0.2]))]
    assert "floor" in ph.trajectory(pts, 1.0).reason


def test_trajectory_message_decoding():
    from hw_interface.setpoint import NO_COMMAND, decode_waypoints, encode_waypoints

    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    nan = float("nan")
    msg = mav.trajectory_representation_waypoints_encode(
        0, 2, [1.0, 2.0, nan, nan, nan], [0.5, 0.0, nan, nan, nan], [-1.0, -2.0, nan, nan, nan],
        [0.3, nan, nan, nan, nan], [0.4, nan, nan, nan, nan], [0.0, nan, nan, nan, nan],
        *([[nan] * 5] * 3), [0.0, nan, nan, nan, nan], [nan] * 5, [NO_COMMAND] * 5)
    pts = decode_waypoints(M.MAVLink(None).decode(bytearray(msg.pack(mav))))
    np.testing.assert_allclose(pts[0].position_enu_m, [0.5, 1.0, 1.0])   # N 1, E 0.5, D -1
    assert pts[0].speed_m_s == pytest.approx(0.5) and pts[1].speed_m_s is None
    assert pts[0].yaw_enu_rad == pytest.approx(math.pi / 2) and pts[1].yaw_enu_rad is None
    back = decode_waypoints(M.MAVLink(None).decode(bytearray(
        encode_waypoints(mav, 0, [(1, 2, 3)], 0.7).pack(mav))))
    np.testing.assert_allclose(back[0].position_enu_m, [1, 2, 3], atol=1e-6)
    assert back[0].speed_m_s == pytest.approx(0.7)
    bad = mav.trajectory_representation_waypoints_encode(
        0, 1, [1.0] + [nan] * 4, [0.0] + [nan] * 4, [-1.0] + [nan] * 4,
        *([[nan] * 5] * 8), [M.MAV_CMD_NAV_LAND] + [NO_COMMAND] * 4)
    with pytest.raises(SetpointRejected, match="command 21 not supported"):
        decode_waypoints(M.MAVLink(None).decode(bytearray(bad.pack(mav))))
