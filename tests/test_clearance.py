"""The failsafe's obstacle rules (flightctl/service/clearance.py), and the guided descent
flown on an independent RK4 plant whose own aperture and ground checks judge it."""

import dataclasses
import math

import numpy as np
import pytest

from flightctl import load_scenario
from flightctl.config import Box
from flightctl.service.clearance import Clearance, HoldPlan, Obstacle, Plan
from flightctl.service.degraded import (
    STATE_WEIGHTS,
    DeadReckoning,
    GuidedDescent,
    LevelRegulator,
    RegulatorInput,
    tilt_rad,
)
from sitl.plant import Plant, PlantEvent

APERTURE = load_scenario("aperture")            # wall x in [0.9, 1.1], gap z 2.3 .. 2.5
VEHICLE = APERTURE.vehicle
# the plant's state 50-60 ms after an estimate was lost in flights of the aperture with
# ST-MPC (sitl lockstep logs): before the wall at 1.5 m/s, tilted 35 deg still speeding
# up (odometry frozen at 0.25 s); and at 3.1 m/s 0.12 m before the wall, 4 cm below the
# gap and climbing at 1.1 m/s (odometry stopped at 0.5 s)
BEFORE_WALL = [0.1496, -0.0019, 2.0499, 1.5055, -0.0297, 0.4452, 0.9527, 0.0281, 0.2992,
               0.0447, 0.1439, -0.2364, 0.8061]
AT_THE_GAP = [0.7831, -0.0274, 2.2658, 3.08, -0.1295, 1.0817, 0.9819, 0.0002, 0.1039,
              0.1586, -1.6178, -3.1845, 0.7051]


def test_the_aperture_wall_is_two_boxes_around_the_gap_inflated_only_horizontally():
    c = Clearance.of_scenario(APERTURE, margin_m=0.1)
    below, above = c.obstacles
    assert below.lower_m[0:2] == pytest.approx((0.8, -1.1)) and below.upper_m[2] == 2.3
    assert above.lower_m[2] == 2.5 and below.wall and above.wall
    assert Obstacle((0, 0, 0), (1, 1, 1)).inflated(0.2).lower_m == pytest.approx(
        (-0.2, -0.2, -0.2))


def test_plans_on_the_aperture():
    c = Clearance.of_scenario(APERTURE)
    # far from the wall: hold where the braking ends, ahead (not back at the take-over)
    p = c.plan([-3.0, 0.0, 2.0], [1.0, 0.0])
    assert p.kind is Plan.HOLD
    assert p.hold_xy_m == pytest.approx([-3.0 + Clearance.stopping_distance_m(1.0), 0.0])
    # the wall within reach of the brake: brake, hold where it took over
    p = c.plan(BEFORE_WALL[0:3], BEFORE_WALL[3:5])
    assert p.kind is Plan.STOP_SHORT and p.hold_xy_m == pytest.approx(BEFORE_WALL[0:2])
    # too close to stop, lined up with the gap: through it at the gap's height, then hold
    p = c.plan(AT_THE_GAP[0:3], AT_THE_GAP[3:5], climb_m_s=AT_THE_GAP[5])
    assert p.kind is Plan.PASS and p.pass_z_m == 2.4 and p.hold_xy_m[0] > 1.2
    # already in the wall's margin band at the gap's lower edge (a service killed 0.1 s
    # before the wall, its plant 60 ms later, sitl lockstep): STOP_SHORT braked 1 cm into
    # the band at 3.1 m/s and flew into the wall; only the gap is left
    p = c.plan([0.81, -0.01, 2.30], [3.09, -0.02], climb_m_s=0.07)
    assert p.kind is Plan.PASS and p.pass_z_m == 2.4 and p.hold_xy_m[0] > 1.2
    # past the wall, going away from it: hold ahead
    assert c.plan([1.4, 0.0, 2.4], [2.0, 0.0]).kind is Plan.HOLD
    # at rest over the wall's footprint: moved off it, to the nearer face
    p = c.plan([1.05, 0.0, 1.5], [0.0, 0.0])
    assert p.kind is Plan.HOLD and p.hold_xy_m[0] == pytest.approx(1.2 + 1e-3)


def test_never_descends_onto_an_obstacle_and_steers_a_pass_to_the_gap():
    c = Clearance.of_scenario(APERTURE)
    assert c.climb_ref(None, [1.0, 0.0, 1.5], -0.5) == 0.0      # over the wall: hold
    assert c.climb_ref(None, [1.0, 0.0, 1.5], 0.3) == 0.3       # climbing is fine
    assert c.climb_ref(None, [0.5, 0.0, 1.5], -0.5) == -0.5     # clear: descend
    p = c.plan(AT_THE_GAP[0:3], AT_THE_GAP[3:5], climb_m_s=AT_THE_GAP[5])
    assert c.climb_ref(p, [0.85, 0.0, 2.2], -0.5) > 0.5         # below the gap: up
    assert c.climb_ref(p, [0.95, 0.0, 2.45], 0.0) < 0.0         # above its centre: down
    assert c.past(p, [1.25, 0.0, 2.4]) and not c.past(p, [1.0, 0.0, 2.4])
    # a keep-out box on the ground under the hold point: the hold moves off it and the
    # descent waits until clear of its (inflated) footprint
    box = Box((0.0, 1.0), (-0.5, 0.5), (0.0, 0.8))
    scene = dataclasses.replace(APERTURE, aperture=None, envelope=dataclasses.replace(
        APERTURE.envelope, keep_out=(box,), keep_out_margin_m=0.3))
    c = Clearance.of_scenario(scene, margin_m=0.1)
    p = c.plan([0.4, 0.3, 2.0], [0.0, 0.0])
    np.testing.assert_allclose(p.hold_xy_m, [0.4, 0.8 + 1e-3])  # the nearest face: +y
    assert c.climb_ref(None, [0.4, 0.3, 2.0], -0.5) == 0.0
    assert c.climb_ref(None, [0.4, 0.9, 2.0], -0.5) == -0.5


def fly_guided(x0, clearance, seconds=8.0, period_s=0.02, brake_weights=None):
    """The service's side after it lost the estimate at x0: attitude, rates and climb from
    the truth (the autopilot's), the horizontal velocity and position dead-reckoned from
    x0 on the nominal model. Returns the plant's states and its first event."""
    plant = Plant(VEHICLE, period_s, np.asarray(x0, float), aperture=APERTURE.aperture)
    kw = {} if brake_weights is None else {"brake_weights": brake_weights}
    guide = GuidedDescent(LevelRegulator(VEHICLE, period_s, **kw), clearance)
    dr = DeadReckoning(VEHICLE, young_s=1.0)
    dr.measured(plant.x[3:5], 0.0, plant.x[0:2], plant.x[6:10])
    guide.height_fixed(plant.x[2], 0.0, plant.x[5])
    guide.take_over(dr)
    return descend(plant, guide, dr, seconds, period_s)


def descend(plant, guide, dr, seconds, period_s):
    """Step the plant under the guided descent (climb rate command -0.5 m/s from 0.5 s on)
    until its first event or `seconds`. Returns the plant's states and that event."""
    xs, t = [plant.x.copy()], 0.0
    for _ in range(round(seconds / period_s)):
        x = plant.x
        inp = RegulatorInput(x[6:10], x[10:13], dr.velocity_enu, x[5], dr.displacement_enu)
        u = guide.command(inp, -0.5 if t >= 0.5 else 0.0, t, dr)
        step = plant.step(u)
        t += period_s
        dr.propagate(t, step.x[6:10], u)
        xs.append(step.x.copy())
        if step.event is not None:
            return np.array(xs), step.event
    return np.array(xs), None


@pytest.mark.parametrize("x0", [BEFORE_WALL, AT_THE_GAP], ids=["stop-short", "pass"])
def test_the_guided_descent_keeps_off_the_wall_and_lands_upright(x0):
    xs, event = fly_guided(x0, Clearance.of_scenario(APERTURE))
    assert event is PlantEvent.GROUND_COLLISION, event      # not the aperture's wall
    x = xs[-1]
    assert math.degrees(tilt_rad(x[6:10])) < 5.0 and -x[5] <= 0.6
    assert np.hypot(x[3], x[4]) < 0.5
    if x0 is BEFORE_WALL:
        assert xs[:, 0].max() < 0.9                          # stopped in front of it
    else:
        assert xs[-1, 0] > 1.1                               # through the gap, beyond


def test_the_brake_stops_shorter_than_the_hold_gain():
    # the hold gain's weights as the brake's: as far as the regulator gets without braking
    soft = fly_guided(BEFORE_WALL, Clearance.of_scenario(APERTURE), seconds=1.5,
                      brake_weights=STATE_WEIGHTS)[0]
    hard = fly_guided(BEFORE_WALL, Clearance.of_scenario(APERTURE), seconds=1.5)[0]
    # (0.655 against 0.704 m: the hold gain pulls back to its point harder since its
    # displacement weight is 20, and both fly the brake's collective)
    assert hard[:, 0].max() < soft[:, 0].max() - 0.04, (hard[:, 0].max(), soft[:, 0].max())


def test_dead_reckoning_keeps_the_fix_and_the_hold_point():
    dr = DeadReckoning(VEHICLE, young_s=1.0)
    dr.measured([1.0, 0.0, 0.0], 0.0, [2.0, 3.0])
    np.testing.assert_allclose(dr.position_enu, [2.0, 3.0])
    dr.hold_at([2.5, 3.0])
    np.testing.assert_allclose(dr.displacement_enu, [-0.5, 0.0])
    dr.measured([1.0, 0.0, 0.0], 0.1)              # no position: integrated on
    np.testing.assert_allclose(dr.position_enu, [2.1, 3.0])
    assert dr.believed
    level, u = np.array([1.0, 0, 0, 0]), np.full(4, VEHICLE.hover_input)
    dr.propagate(1.2, level, u)                     # past young_s: no longer believed
    assert not dr.believed


def test_dead_reckoning_follows_the_plant_through_the_brake():
    # the brake swings the thrust axis by 4-6 deg a step: the dead reckoning (on the true
    # attitude and the commands that acted, nominal parameters) must stay on the plant's
    # truth; with the end-of-step axis it lagged 0.09 m/s behind after 0.2 s
    period_s = 0.02
    plant = Plant(VEHICLE, period_s, np.asarray(BEFORE_WALL, float))
    guide = GuidedDescent(LevelRegulator(VEHICLE, period_s), Clearance.of_scenario(APERTURE))
    dr = DeadReckoning(VEHICLE, young_s=1.0)
    dr.measured(plant.x[3:5], 0.0, plant.x[0:2], plant.x[6:10])
    guide.height_fixed(plant.x[2], 0.0)
    guide.take_over(dr)
    worst_v = worst_r = 0.0
    for k in range(1, 41):                         # 0.8 s: the brake and the stop
        x = plant.x
        u = guide.command(RegulatorInput(x[6:10], x[10:13], dr.velocity_enu, x[5],
                                         dr.displacement_enu), 0.0, (k - 1) * period_s, dr)
        step = plant.step(u)
        dr.propagate(k * period_s, step.x[6:10], u)
        worst_v = max(worst_v, float(np.hypot(*(dr.velocity_enu - step.x[3:5]))))
        worst_r = max(worst_r, float(np.hypot(*(dr.position_enu - step.x[0:2]))))
    assert worst_v < 0.01 and worst_r < 0.005, (worst_v, worst_r)


def test_the_take_over_plans_on_the_height_of_now():
    # aperture, nominal, estimate lost at 0.5 s: the last fix 2.20 m, 0.06 s later the
    # vehicle has climbed at 1.08 m/s into the gap's band (2.26 m); planned on the fix's
    # height the gap looked out of reach (STOP_SHORT: it went through and flew back into
    # the wall), on the height of now it is a PASS
    c = Clearance.of_scenario(APERTURE)
    dr = DeadReckoning(VEHICLE, young_s=1.0)
    dr.measured([3.04, -0.14, 0.0], 0.06, [0.72, -0.02])
    # (0.08 m before the wall's inflated face at 3 m/s nothing upright stops for it, so
    # even the stale height now tries the gap: `HOPELESS_DECELERATION_M_S2`)
    assert c.plan([0.72, -0.02, 2.20], [3.04, -0.14], climb_m_s=1.08).kind is Plan.PASS
    assert c.plan([0.45, -0.02, 2.0], [3.04, -0.14], climb_m_s=1.08).kind \
        is Plan.STOP_SHORT                  # 0.35 m, 0.3 m low: the rule of reach
    now = GuidedDescent(LevelRegulator(VEHICLE, 0.02), c)
    now.height_fixed(2.20, 0.0, 1.08)
    now.advance_height(0.06, 1.08)
    assert now.height_m == pytest.approx(2.2648)
    assert now.take_over(dr).kind is Plan.PASS


# aperture at 51 deg, nominal, ATTITUDE_QUATERNION and odometry lost at 0.5 s: the plant
# 0.1 s later (sitl lockstep log), in the gap at 3.7 m/s, carried through it
IN_THE_GAP = [0.9941, -0.0608, 2.3254, 3.6572, -0.376, 1.2443, 0.9766, 0.0828, 0.0835,
              0.1799, -1.9916, -4.6777, 0.9451]


def test_a_stop_short_carried_through_the_gap_does_not_fly_back_through_the_wall():
    # planned on a fix 4 steps old (0.14 m behind, 0.05 m lower: the vehicle's own failsafe
    # did so, before `HOPELESS_DECELERATION_M_S2`), the gap looked out of reach:
    # STOP_SHORT, hold at the take-over point. The
    # momentum carries the vehicle through the gap anyway; the way back to that point then
    # goes through the wall, so it must hold beyond it instead (it flew back into the wall
    # 2.2 s later)
    c = Clearance.of_scenario(APERTURE)
    stale = HoldPlan(Plan.STOP_SHORT, np.array([0.64, -0.03]))   # as the vehicle planned
    assert not c.blocked(stale, [0.7, 0.0, 2.2]) and not c.blocked(stale, [0.85, 0.0, 2.2])
    assert not c.blocked(stale, [1.0, 0.0, 2.4])              # in the gap: the way is open
    assert c.blocked(stale, [1.5, 0.0, 2.55]) and c.blocked(stale, [1.5, 0.0, 2.0])
    period_s = 0.02
    plant = Plant(VEHICLE, period_s, np.asarray(IN_THE_GAP, float), aperture=APERTURE.aperture)
    guide = GuidedDescent(LevelRegulator(VEHICLE, period_s), c)
    dr = DeadReckoning(VEHICLE, young_s=1.0)
    dr.measured(plant.x[3:5], 0.0, plant.x[0:2], plant.x[6:10])
    guide.height_fixed(plant.x[2], 0.0, plant.x[5])
    guide.plan, guide.braking = stale, True
    dr.hold_at(stale.hold_xy_m)
    _, event = descend(plant, guide, dr, 8.0, period_s)
    assert event is PlantEvent.GROUND_COLLISION, event       # the ground, not the wall
    assert plant.x[0] > 1.1 and -plant.x[5] <= 0.6           # beyond the wall, gently
