"""`Service.cycle` with flight phases and a ground station's link (fake links, virtual
clock, the real controller): who gets which answer, what goes on the vehicle's wire."""

import numpy as np
import pytest
from test_service_cycle import PERIOD_S, FakeLink, autopilot, odometry, run, wire_speeds

from flightctl import load_scenario, make_controller
from flightctl.model import hover_state
from flightctl.rotors import RotorUnits
from flightctl.service.clock import VirtualClock
from flightctl.service.commands import CommandHandler
from flightctl.service.config import ServiceConfig
from flightctl.service.degraded import DegradedMode
from flightctl.service.estimate import EstimateTracker, plausibility_from
from flightctl.service.failsafe import Failsafe
from flightctl.service.loop import Service, ServiceParts
from flightctl.service.output import CommandOutput
from flightctl.service.phases import FlightPhases, Phase, ground_state
from hw_interface._mavlink import mavlink
from hw_interface.actuators import ActuatorOutput
from hw_interface.autopilot import statustext_of
from hw_interface.setpoint import encode_setpoint

M = mavlink


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("track-A")


def make(scenario, degraded=False):
    """degraded: with the failsafe's level-and-descend regulator (else no attitude source:
    a failsafe hands over)."""
    cfg = ServiceConfig(scenario="track-A", rate_hz=1 / PERIOD_S)
    clock, link, gcs = VirtualClock(), FakeLink(), FakeLink()
    v = scenario.vehicle
    controller = make_controller("mpc", scenario, period_s=PERIOD_S)
    fc = cfg.failsafe
    parts = ServiceParts(
        controller=controller, link=link,
        tracker=EstimateTracker(OdometryFilter_(cfg, v), fc.stale_after_s, clock.now_s,
                                fc.freeze_repeats),
        failsafe=Failsafe(cfg.failsafe, controller.N, v.hover_input),
        output=CommandOutput(RotorUnits.of(v), ActuatorOutput()), clock=clock,
        commands=CommandHandler(link, 1, 191, cfg.link.command_sources),
        initial_state=hover_state(scenario.start),
        phases=FlightPhases(cfg.phases, scenario, v.hover_input), gcs_link=gcs,
        degraded=DegradedMode(v, PERIOD_S, fc.attitude_fresh_s, fc.height_fresh_s,
                              fc.velocity_young_s) if degraded else None)
    service = Service(cfg, parts, rt_apply=lambda _cfg: {})
    service.budget_s = None   # independent of this machine's speed (as test_service_cycle)
    controller.initialize(hover_state(scenario.start), 0.0)
    return service, link, gcs, clock


def OdometryFilter_(cfg, vehicle):
    from hw_interface.odometry import OdometryFilter

    return OdometryFilter(1, plausibility=plausibility_from(cfg.estimate, vehicle))


def command(gcs, cmd, *params, src=(255, 190)):
    p = list(params) + [0.0] * (7 - len(params))
    gcs.deliver(gcs.mav.command_long_encode(1, 191, cmd, 0, *p), *src)


def acks(link):
    return [(m.command, m.result, m.target_system) for m in link.of_type("COMMAND_ACK")]


def texts(link):
    return [statustext_of(m) for m in link.of_type("STATUSTEXT")]


def test_a_ground_station_commands_on_its_own_link_and_never_sees_the_rotors(scenario):
    service, link, gcs, clock = make(scenario)
    x_ground = ground_state(scenario)
    k, t = 0, 0.0

    def cycle():
        nonlocal k, t
        odometry(link, scenario, 1.0 + t, x=x_ground)
        rec = run(service, clock, k, t)
        k, t = k + 1, t + PERIOD_S
        return rec

    cycle()
    command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    rec = cycle()
    assert rec.armed and service.phases.phase is Phase.IDLE
    assert acks(gcs) == [(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED, 255)]
    assert acks(link) == []                              # the ack goes to who asked
    idle = np.sqrt(0.1 * scenario.vehicle.hover_input
                   * scenario.vehicle.input_scale_rad2_s2)
    np.testing.assert_allclose(wire_speeds(link.of_type("HIL_ACTUATOR_CONTROLS")[-1],
                                           scenario.vehicle), idle, rtol=1e-4)
    assert rec.qp_status is None                         # no QP on the ground
    assert gcs.custom_modes[-1] == Phase.IDLE.custom_mode == link.custom_modes[-1]
    # a setpoint on the ground: refused, said on both links, nothing changes
    gcs.deliver(encode_setpoint(gcs.mav, 1, 191, 0, position_enu_m=(0, 0, 1),
                                yaw_enu_rad=0.0), 255, 190)
    cycle()
    assert service.phases.phase is Phase.IDLE
    assert any("setpoint refused: setpoints only in the air" in s for s in texts(gcs))
    assert any("setpoint refused" in s for s in texts(link))
    # a stranger may not take off; an unknown command is unsupported; a takeoff above
    # the vehicle's flight volume is not refused by the phases here (no ceiling), so 1 m
    command(gcs, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0, src=(7, 1))
    command(gcs, M.MAV_CMD_DO_SET_HOME, 1.0)
    command(gcs, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, float("nan"))
    rec = cycle()
    assert acks(gcs)[1:] == [(M.MAV_CMD_NAV_TAKEOFF, M.MAV_RESULT_DENIED, 7),
                             (M.MAV_CMD_DO_SET_HOME, M.MAV_RESULT_UNSUPPORTED, 255),
                             (M.MAV_CMD_NAV_TAKEOFF, M.MAV_RESULT_ACCEPTED, 255)]
    assert service.phases.phase is Phase.TAKEOFF and rec.qp_status == "solved"
    assert rec.reinitialised                             # the controller starts here
    assert any(s == "flightctl phase takeoff: takeoff" for s in texts(gcs))
    assert gcs.of_type("HIL_ACTUATOR_CONTROLS") == []
    assert gcs.custom_modes[-1] == Phase.TAKEOFF.custom_mode
    # a second takeoff is temporarily rejected (not on the ground)
    command(gcs, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
    cycle()
    assert acks(gcs)[-1][:2] == (M.MAV_CMD_NAV_TAKEOFF, M.MAV_RESULT_TEMPORARILY_REJECTED)
    # land on command: the thrust comes down on the ground, touchdown disarms
    command(gcs, M.MAV_CMD_NAV_LAND)
    for _ in range(60):
        rec = cycle()
        if not rec.armed:
            break
    assert not rec.armed and service.phases.phase is Phase.DISARMED
    assert any(s == "flightctl phase disarmed: touchdown" for s in texts(gcs))


def test_after_a_failsafe_the_vehicle_holds_where_it_is_and_no_command_starts_anything(
        scenario):
    """Armed in the air (MISSION), ODOMETRY stops: LEVEL. A mission start, a takeoff and
    a setpoint sent meanwhile are refused (nothing they start would be flown). On recovery
    the phase is HOLD at the estimate the service recovered on, not the mission's
    reference, which ran on while the regulator flew."""
    service, link, gcs, clock = make(scenario, degraded=True)
    k, t, est_t = 0, 0.0, 1.0
    offset = np.array([0.3, -0.2, 0.1])     # away from the reference: a hold is seen

    def cycle(with_odometry=True):
        nonlocal k, t, est_t
        if with_odometry:
            x = hover_state(scenario.start + offset)
            x[0] += 1e-4 * k                # not a frozen estimator
            odometry(link, scenario, est_t, x=x)
            est_t += PERIOD_S
        autopilot(link, t)
        rec = run(service, clock, k, t)
        k, t = k + 1, t + PERIOD_S
        return rec

    cycle()
    command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    for _ in range(5):
        rec = cycle()
    assert rec.armed and service.phases.phase is Phase.MISSION
    for _ in range(6):
        rec = cycle(with_odometry=False)
    assert rec.mode == "level"
    command(gcs, M.MAV_CMD_MISSION_START)
    command(gcs, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
    gcs.deliver(encode_setpoint(gcs.mav, 1, 191, 0, position_enu_m=(2, 0, 1.5),
                                yaw_enu_rad=0.0), 255, 190)
    rec = cycle(with_odometry=False)
    assert acks(gcs)[-2:] == [
        (M.MAV_CMD_MISSION_START, M.MAV_RESULT_TEMPORARILY_REJECTED, 255),
        (M.MAV_CMD_NAV_TAKEOFF, M.MAV_RESULT_TEMPORARILY_REJECTED, 255)]
    assert "MISSION_START temporarily_rejected: failsafe level" in texts(gcs)
    assert any("setpoint refused: failsafe level" in s for s in texts(gcs))
    assert service.phases.phase is Phase.MISSION      # nothing changed
    recs = [cycle() for _ in range(8)]
    recovered = next(i for i, r in enumerate(recs) if r.reinitialised)
    assert recs[recovered + 1].mode == "nominal"
    assert service.phases.phase is Phase.HOLD
    assert service.phases.transitions[-1].cause.value == "failsafe recovered"
    # held where the estimate was when it recovered (the odometry sent in that cycle)
    x_recovered = scenario.start + offset + np.array([1e-4 * (recovered + 13), 0, 0])
    pos, vel, _ = service.phases.reference(np.array([t, t + 5.0]))
    np.testing.assert_allclose(pos, [x_recovered, x_recovered], atol=1e-9)
    np.testing.assert_array_equal(vel, 0.0)
