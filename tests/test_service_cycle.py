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
from flightctl.service.config import ServiceConfig
from flightctl.service.estimate import EstimateTracker
from flightctl.service.failsafe import Cause, Failsafe, Mode
from flightctl.service.loop import Service, ServiceParts
from flightctl.service.output import CommandOutput
from hw_interface._mavlink import mavlink
from hw_interface.actuators import ActuatorOutput
from hw_interface.odometry import OdometryFilter, encode_odometry

PERIOD_S = 0.02


class FakeLink:
    """In-memory link: `deliver` queues messages as if received; `sent` keeps the output."""

    def __init__(self):
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        self.inbox: list = []
        self.sent: list = []
        self.drop_counts: dict = {}

    def deliver(self, msg, src_system=1, src_component=1):
        sender = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.inbox.append(mavlink.MAVLink(None).decode(bytearray(msg.pack(sender))))

    def poll(self, max_messages):
        out, self.inbox = self.inbox[:max_messages], self.inbox[max_messages:]
        return out

    def send(self, msg):
        self.sent.append(msg)

    def send_heartbeat_if_due(self, now_s):
        return False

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
        tracker=EstimateTracker(OdometryFilter(1), cfg.failsafe.stale_after_s, clock.now_s),
        failsafe=Failsafe(cfg.failsafe, controller.N, v.hover_input),
        output=CommandOutput(RotorUnits.of(v), ActuatorOutput()), clock=clock,
        initial_state=hover_state(scenario.start))
    service = Service(cfg, parts, arm=arm, rt_apply=lambda _cfg: {})
    controller.initialize(hover_state(scenario.start), 0.0)
    return service, link, clock


def odometry(link, scenario, t_s, src_system=1, **kw):
    x = hover_state(scenario.start)
    link.deliver(encode_odometry(link.mav, t_s, x, **kw), src_system=src_system)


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
    link.deliver(link.mav.command_long_encode(1, 191, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                              0, 0, 0, 0, 0, 0, 0), src_system=255,
                 src_component=190)
    odometry(link, scenario, 1.0 + 2 * PERIOD_S)
    rec = run(service, clock, 2, 2 * PERIOD_S)
    assert rec.mode == "disarmed" and not rec.armed and rec.command_rad_s == [0.0] * 4
    ack = link.of_type("COMMAND_ACK")[-1]
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.target_system == 255
    assert service.failsafe.mode is Mode.DISARMED
