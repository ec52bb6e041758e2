"""`Service.cycle` on its own: a real controller and failsafe, a fake link and a fake clock.

The fake link hands the loop real MAVLink messages (packed by a vehicle-side MAVLink object
and parsed back, so sender ids are real) and keeps what the loop sends. Commands are judged
from the wire (the normalised controls the vehicle would decode), against rotor speeds
computed here from the vehicle's parameters.
"""

import math

import numpy as np
import pytest

from flightctl import load_scenario, make_controller
from flightctl.model import hover_state
from flightctl.rotors import RotorUnits
from flightctl.service.clock import VirtualClock
from flightctl.service.commands import CommandHandler
from flightctl.service.config import ServiceConfig
from flightctl.service.estimate import EstimateTracker, plausibility_from
from flightctl.service.failsafe import Cause, Failsafe, Mode
from flightctl.service.loop import Service, ServiceParts
from flightctl.service.output import CommandOutput
from hw_interface._mavlink import mavlink
from hw_interface.actuators import ActuatorOutput
from hw_interface.odometry import OdometryFilter, encode_odometry
from hw_interface.reject import RejectReason

PERIOD_S = 0.02


class FakeLink:
    """In-memory link: `deliver` queues messages as if received; `sent` keeps the output."""

    def __init__(self):
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        self.inbox: list = []
        self.sent: list = []
        self.drop_counts: dict = {}
        self.heartbeats: list = []

    def deliver(self, msg, src_system=1, src_component=1):
        sender = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.inbox.append(mavlink.MAVLink(None).decode(bytearray(msg.pack(sender))))

    def poll(self, max_messages):
        out, self.inbox = self.inbox[:max_messages], self.inbox[max_messages:]
        return out

    def send(self, msg):
        self.sent.append(msg)

    def send_heartbeat_if_due(self, now_s, system_status, base_mode):
        self.heartbeats.append((system_status, base_mode))
        return True

    def peer_alive(self, now_s, timeout_s):
        return True

    def close(self):
        pass

    def of_type(self, kind):
        return [m for m in self.sent if m.get_type() == kind]


class NanController:
    """Wraps a real controller; its feedback returns NaN from cycle `from_call` on."""

    def __init__(self, inner, from_call):
        self._inner, self._from, self._calls = inner, from_call, 0

    def feedback(self, x, t):
        u = self._inner.feedback(x, t)
        self._calls += 1
        return np.full(4, math.nan) if self._calls >= self._from else u

    def __getattr__(self, name):
        return getattr(self._inner, name)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("track-A")


@pytest.fixture(scope="module")
def shared_controller(scenario):
    return make_controller("st-mpc", scenario, period_s=PERIOD_S)


def make_service(scenario, controller, arm=True):
    cfg = ServiceConfig(scenario="track-A", rate_hz=1 / PERIOD_S)
    clock = VirtualClock()
    link = FakeLink()
    v = scenario.vehicle
    parts = ServiceParts(
        controller=controller, link=link,
        tracker=EstimateTracker(OdometryFilter(1, plausibility=plausibility_from(cfg.estimate)),
                                cfg.failsafe.stale_after_s, clock.now_s),
        failsafe=Failsafe(cfg.failsafe, controller.N, v.hover_input),
        output=CommandOutput(RotorUnits.of(v), ActuatorOutput()), clock=clock,
        commands=CommandHandler(link, 1, 191, cfg.link.command_sources),
        initial_state=hover_state(scenario.start))
    service = Service(cfg, parts, arm=arm, rt_apply=lambda _cfg: {})
    controller.initialize(hover_state(scenario.start), 0.0)
    return service, link, clock


def odometry(link, scenario, t_s, src_system=1, position=None, **kw):
    x = hover_state(scenario.start if position is None else position)
    link.deliver(encode_odometry(link.mav, t_s, x, **kw), src_system=src_system)


def arm_disarm(link, arm, src_system=255, src_component=190, target=(1, 191)):
    link.deliver(link.mav.command_long_encode(*target, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                              0, float(arm), 0, 0, 0, 0, 0, 0),
                 src_system=src_system, src_component=src_component)


def wire_speeds(msg, vehicle):
    """Rotor speeds the vehicle reads from a HIL_ACTUATOR_CONTROLS (linear in speed)."""
    c = np.asarray(msg.controls[:4])
    w_min, w_max = vehicle.rotor_speed_min_rad_s, vehicle.rotor_speed_max_rad_s
    return w_min + c * (w_max - w_min)


def run(service, clock, k, t_s):
    clock.set(t_s)
    return service.cycle(k, t_s, t_s)


def hover_speed(vehicle):
    # m g = 4 k_f w^2 with the nominal parameters
    return math.sqrt(vehicle.mass_kg * vehicle.gravity_m_s2 / (4 * vehicle.thrust_coefficient))


def test_arms_at_the_first_valid_estimate_and_sends_the_controllers_command(scenario,
                                                                          shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    rec = run(service, clock, 0, 0.0)                     # no estimate yet: disarmed
    assert rec.estimate == "none" and not rec.armed and rec.mode == "disarmed"
    msg = link.of_type("HIL_ACTUATOR_CONTROLS")[-1]
    assert msg.mode == 0 and list(msg.controls) == [0.0] * 16
    odometry(link, scenario, 1.0)
    rec = run(service, clock, 1, PERIOD_S)
    assert rec.armed and rec.mode == "nominal" and rec.qp_status == "solved"
    w = wire_speeds(link.of_type("HIL_ACTUATOR_CONTROLS")[-1], scenario.vehicle)
    np.testing.assert_allclose(w, rec.command_rad_s, rtol=1e-5, atol=1e-3)  # float32 wire
    # a second route: the same controller initialised and run directly at that estimate
    # and flight time 0, the speed computed here from u = w^2 / scale
    x = hover_state(scenario.start)
    shared_controller.initialize(x, 0.0, max_iter=5)
    u = shared_controller.feedback(x, 0.0)
    v = scenario.vehicle
    expected = np.clip(np.sqrt(np.maximum(u, 0) * v.input_scale_rad2_s2),
                       v.rotor_speed_min_rad_s, v.rotor_speed_max_rad_s)
    np.testing.assert_allclose(w, expected, rtol=1e-5, atol=1e-2)


def test_stale_estimate_holds_then_hovers_on_the_fake_clock(scenario, shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    held = run(service, clock, 0, 0.0).command_rad_s
    t, k = 0.0, 1
    modes = []
    while t < 0.2:                                        # no further odometry
        t += PERIOD_S
        modes.append(run(service, clock, k, t))
        k += 1
    stale = [r for r in modes if r.estimate == "stale"]
    assert stale and all(r.estimate_age_ms > 100.0 for r in stale)
    assert all(r.estimate == "valid" for r in modes if r.tick_s <= 0.1 + 1e-9)
    first = stale[0]
    assert first.mode == "hold" and first.command_rad_s == held
    hover = [r for r in modes if r.mode == "hover"]
    assert hover and hover[0].k == first.k + 1
    np.testing.assert_allclose(hover[0].command_rad_s, hover_speed(scenario.vehicle), rtol=1e-9)
    assert service.failsafe.cause is Cause.ESTIMATE_STALE


def test_a_non_finite_controller_command_never_leaves(scenario, shared_controller):
    service, link, clock = make_service(scenario, NanController(shared_controller, 3))
    for k in range(5):
        odometry(link, scenario, 1.0 + k * PERIOD_S)
        rec = run(service, clock, k, k * PERIOD_S)
    for msg in link.of_type("HIL_ACTUATOR_CONTROLS"):
        assert all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in msg.controls)
    assert service.failsafe.transitions[1].cause is Cause.NON_FINITE_COMMAND
    assert rec.mode in ("hold", "hover") and rec.armed


def test_strangers_do_not_move_the_estimate_and_disarm_is_acknowledged(scenario,
                                                                       shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    odometry(link, scenario, 50.0, src_system=77)          # another system: dropped
    odometry(link, scenario, 1.0 + PERIOD_S)
    rec = run(service, clock, 1, PERIOD_S)
    assert rec.estimate == "valid" and service.tracker.estimate.time_s == pytest.approx(1.02)
    arm_disarm(link, False)
    odometry(link, scenario, 1.0 + 2 * PERIOD_S)
    rec = run(service, clock, 2, 2 * PERIOD_S)
    assert rec.mode == "disarmed" and not rec.armed and rec.command_rad_s == [0.0] * 4
    ack = link.of_type("COMMAND_ACK")[-1]
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.target_system == 255
    assert service.failsafe.mode is Mode.DISARMED


def statustexts(link):
    return [m.text for m in link.of_type("STATUSTEXT")]


def test_commands_only_from_command_sources_and_every_one_acknowledged(scenario,
                                                                       shared_controller):
    # probe 2: ARM_DISARM from system 77 disarmed the vehicle in flight
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    arm_disarm(link, False, src_system=77, src_component=1)
    odometry(link, scenario, 1.02)
    rec = run(service, clock, 1, PERIOD_S)
    assert rec.armed and rec.mode == "nominal"
    ack = link.of_type("COMMAND_ACK")[-1]
    assert (ack.result, ack.target_system, ack.target_component) == (
        mavlink.MAV_RESULT_DENIED, 77, 1)
    assert any("denied" in t and "77/1" in t for t in statustexts(link))
    # a command we do not implement: UNSUPPORTED, with a status text
    link.deliver(link.mav.command_long_encode(1, 191, mavlink.MAV_CMD_NAV_TAKEOFF, 0,
                                              0, 0, 0, 0, 0, 0, 5), src_system=255,
                 src_component=190)
    # addressed to another component: not ours, no answer
    arm_disarm(link, False, target=(1, 1))
    odometry(link, scenario, 1.04)
    rec = run(service, clock, 2, 2 * PERIOD_S)
    acks = link.of_type("COMMAND_ACK")
    assert len(acks) == 2 and acks[-1].result == mavlink.MAV_RESULT_UNSUPPORTED
    assert rec.armed
    assert service.commands.counts == {"accepted": 0, "denied": 1, "unsupported": 1,
                                       "temporarily_rejected": 0}


def test_arming_without_an_estimate_is_temporarily_rejected(scenario, shared_controller):
    service, link, clock = make_service(scenario, shared_controller, arm=False)
    arm_disarm(link, True, src_system=1, src_component=1)      # the vehicle's autopilot
    rec = run(service, clock, 0, 0.0)
    assert not rec.armed
    assert link.of_type("COMMAND_ACK")[-1].result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    odometry(link, scenario, 1.0)
    arm_disarm(link, True, src_system=1, src_component=1)
    rec = run(service, clock, 1, PERIOD_S)
    assert rec.armed and link.of_type("COMMAND_ACK")[-1].result == mavlink.MAV_RESULT_ACCEPTED


def test_failsafe_transitions_are_status_texts_and_the_heartbeat_follows(scenario,
                                                                         shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    run(service, clock, 0, 0.0)
    assert link.heartbeats[-1] == (mavlink.MAV_STATE_STANDBY, 0)
    odometry(link, scenario, 1.0)
    run(service, clock, 1, PERIOD_S)
    assert link.heartbeats[-1] == (mavlink.MAV_STATE_ACTIVE, mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    t, k = PERIOD_S, 2
    states = []
    while t < 0.25:                                         # odometry stops
        t += PERIOD_S
        rec = run(service, clock, k, t)
        states.append((rec.mode, link.heartbeats[-1][0]))
        k += 1
    assert ("hold", mavlink.MAV_STATE_CRITICAL) in states
    assert ("hover", mavlink.MAV_STATE_EMERGENCY) in states
    texts = statustexts(link)
    assert "flightctl nominal: armed" in texts
    assert "flightctl hold: estimate stale" in texts
    assert "flightctl hover: estimate stale" in texts
    sev = {m.text: m.severity for m in link.of_type("STATUSTEXT")}
    assert sev["flightctl hover: estimate stale"] == mavlink.MAV_SEVERITY_EMERGENCY


def test_an_estimator_reset_reinitialises_the_controller_at_the_new_estimate(
        scenario, shared_controller):
    # probe 4 at the service: time near 0 and reset_counter + 1 keeps the vehicle flying
    service, link, clock = make_service(scenario, shared_controller)
    for k in range(3):
        odometry(link, scenario, 5.0 + k * PERIOD_S)
        run(service, clock, k, k * PERIOD_S)
    moved = np.array(scenario.start) + [0.3, 0.0, 0.0]     # the reset moved the estimate
    odometry(link, scenario, 0.001, position=moved, reset_counter=1)
    rec = run(service, clock, 3, 3 * PERIOD_S)
    assert rec.estimate == "valid" and rec.mode == "nominal" and rec.reinitialised
    assert rec.position == pytest.approx(list(moved), abs=1e-6)
    # the controller plans from there: its (shifted) linearisation starts near the new
    # estimate, not near the old one 0.3 m away
    assert abs(service.controller.rti.x_bar[0][0] - moved[0]) < 0.05
    odometry(link, scenario, 0.021, position=moved, reset_counter=1)
    rec = run(service, clock, 4, 4 * PERIOD_S)
    assert rec.estimate == "valid" and rec.mode == "nominal" and not rec.reinitialised


def test_an_implausible_estimate_reaches_nothing(scenario, shared_controller):
    # probe 1 at the service: |r| = 1e30 is rejected, held, and the next good one flies on
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    odometry(link, scenario, 1.02, position=[1e30, 0.0, 1.0])
    rec = run(service, clock, 1, PERIOD_S)
    assert rec.estimate == "invalid" and rec.mode == "hold" and rec.qp_status is None
    assert service.tracker.gate.reject_counts[RejectReason.IMPLAUSIBLE] == 1
    odometry(link, scenario, 1.04)
    rec = run(service, clock, 2, 2 * PERIOD_S)
    assert rec.estimate == "valid" and rec.mode == "nominal" and rec.qp_status == "solved"
