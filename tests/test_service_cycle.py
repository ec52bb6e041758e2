"""`Service.cycle` on its own: a real controller and failsafe, a fake link and a fake clock.

The fake link hands the loop real MAVLink messages (packed by a vehicle-side MAVLink object
and parsed back, so sender ids are real) and keeps what the loop sends. Commands are judged
from the wire (the normalised controls the vehicle would decode), against rotor speeds
computed here from the vehicle's parameters.
"""

import json
import math

import numpy as np
import pytest

from flightctl import load_scenario, make_controller
from flightctl.model import hover_state
from flightctl.rotors import RotorUnits
from flightctl.service.clearance import Clearance
from flightctl.service.clock import VirtualClock
from flightctl.service.commands import CommandHandler
from flightctl.service.config import FailsafeConfig, ServiceConfig
from flightctl.service.degraded import DegradedMode, LevelRegulator, RegulatorInput
from flightctl.service.estimate import EstimateTracker, plausibility_from
from flightctl.service.failsafe import Cause, Failsafe, Mode
from flightctl.service.loop import Service, ServiceParts
from flightctl.service.output import CommandOutput
from hw_interface._mavlink import mavlink
from hw_interface.actuators import ActuatorOutput
from hw_interface.autopilot import encode_attitude_quaternion, encode_vfr_hud, statustext_of
from hw_interface.odometry import OdometryFilter, encode_odometry
from hw_interface.reject import RejectReason

PERIOD_S = 0.02
STALE_S = FailsafeConfig().stale_after_s
LAST_VALID_S = math.floor(STALE_S / PERIOD_S + 1e-9) * PERIOD_S
"""The last cycle (after an estimate at 0) whose estimate is still fresh: 0.04 s at 0.05 s."""


class FakeLink:
    """In-memory link: `deliver` queues messages as if received; `sent` keeps the output."""

    def __init__(self):
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        self.inbox: list = []
        self.sent: list = []
        self.drop_counts: dict = {}
        self.heartbeats: list = []
        self.custom_modes: list = []

    def deliver(self, msg, src_system=1, src_component=1):
        sender = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.inbox.append(mavlink.MAVLink(None).decode(bytearray(msg.pack(sender))))

    superseded_count = 0

    def superseded(self, msg_id):
        return 0

    def poll(self, max_messages, newest_only=frozenset()):
        out, self.inbox = self.inbox[:max_messages], self.inbox[max_messages:]
        return out

    def send(self, msg):
        self.sent.append(msg)

    def send_heartbeat_if_due(self, now_s, system_status, base_mode, force=False,
                              custom_mode=0):
        self.heartbeats.append((system_status, base_mode))
        self.custom_modes.append(custom_mode)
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

    def feedback(self, x, t, deadline=None, measured_s=None):
        u = self._inner.feedback(x, t, deadline)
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
    fc = cfg.failsafe
    parts = ServiceParts(
        controller=controller, link=link,
        tracker=EstimateTracker(OdometryFilter(1, plausibility=plausibility_from(
                                    cfg.estimate, v)),
                                fc.stale_after_s, clock.now_s, fc.freeze_repeats),
        failsafe=Failsafe(cfg.failsafe, controller.N, v.hover_input),
        output=CommandOutput(RotorUnits.of(v), ActuatorOutput()), clock=clock,
        commands=CommandHandler(link, 1, 191, cfg.link.command_sources),
        initial_state=hover_state(scenario.start),
        degraded=DegradedMode(v, PERIOD_S, fc.attitude_fresh_s, fc.height_fresh_s,
                              fc.velocity_young_s))
    service = Service(cfg, parts, arm=arm, rt_apply=lambda _cfg: {})
    service.budget_s = None   # independent of this machine's speed; the budget's own tests
    controller.initialize(hover_state(scenario.start), 0.0)
    return service, link, clock


def odometry(link, scenario, t_s, src_system=1, position=None, x=None, **kw):
    """ODOMETRY at estimator time t_s; by default hovering at the start (or `position`),
    drifting 0.1 mm/s after t = 1 s (identical values in a row are a frozen estimator)."""
    if x is None:
        x = hover_state(scenario.start if position is None else position)
        x[0] += 1e-4 * max(t_s - 1.0, 0.0)
    link.deliver(encode_odometry(link.mav, t_s, x, **kw), src_system=src_system)


def arm_disarm(link, arm, src_system=255, src_component=190, target=(1, 191), param2=0.0):
    link.deliver(link.mav.command_long_encode(*target, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                              0, float(arm), param2, 0, 0, 0, 0, 0),
                 src_system=src_system, src_component=src_component)


TILTED_Q = np.array([math.cos(0.1), math.sin(0.1), 0.0, 0.0])     # 11.5 deg of roll
TILTED_RATES = np.array([0.5, -0.2, 0.1])


def autopilot(link, t_s, q=TILTED_Q, rates=TILTED_RATES, climb=-0.2):
    """The autopilot's own ATTITUDE_QUATERNION and VFR_HUD, as `flightctl sitl` sends them."""
    link.deliver(encode_attitude_quaternion(link.mav, t_s, q, rates))
    link.deliver(encode_vfr_hud(link.mav, 1.0, climb))


def wire_speeds(msg, vehicle):
    """Rotor speeds the vehicle reads from a HIL_ACTUATOR_CONTROLS (linear in speed)."""
    c = np.asarray(msg.controls[:4])
    w_min, w_max = vehicle.rotor_speed_min_rad_s, vehicle.rotor_speed_max_rad_s
    return w_min + c * (w_max - w_min)


def run(service, clock, k, t_s):
    clock.set(t_s)
    return service.cycle(k, t_s, t_s)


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


def test_stale_estimate_levels_on_the_autopilot_attitude(scenario, shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    t, k, modes = 0.0, 1, []
    level = np.array([1.0, 0.0, 0.0, 0.0])
    while t < 0.2:       # no further odometry; the autopilot's attitude tilts once it is stale
        t += PERIOD_S
        autopilot(link, t, q=level if t <= LAST_VALID_S + 1e-9 else TILTED_Q)
        modes.append(run(service, clock, k, t))
        k += 1
    stale = [r for r in modes if r.estimate == "stale"]
    assert stale and all(r.estimate_age_ms > STALE_S * 1e3 for r in stale)
    assert all(r.estimate == "valid" for r in modes if r.tick_s <= LAST_VALID_S + 1e-9)
    first = stale[0]
    assert first.mode == "level" and first.estimate_age_ms <= (STALE_S + PERIOD_S) * 1e3
    assert service.failsafe.cause is Cause.ESTIMATE_STALE
    # the STATUSTEXT goes out before the first failsafe command
    i_text = next(i for i, m in enumerate(link.sent) if m.get_type() == "STATUSTEXT"
                  and "level" in statustext_of(m))
    assert link.sent[i_text + 1].get_type() == "HIL_ACTUATOR_CONTROLS"
    assert "flightctl level: estimate stale" in statustexts(link)
    # second route: the regulator itself on the autopilot's attitude and climb rate, with the
    # velocity of the last estimate (zero; dead-reckoned on a level attitude until then),
    # brought to this cycle: one period under the previous command, on the mean of the
    # level and the tilted thrust axis (the take-over sees the state of now)
    v = scenario.vehicle
    prev = next(m for m in reversed(link.sent[:i_text]) if m.get_type() == "HIL_ACTUATOR_CONTROLS")
    u_prev = wire_speeds(prev, v) ** 2 / v.input_scale_rad2_s2
    roll = 2 * math.atan2(TILTED_Q[1], TILTED_Q[0])
    axis = 0.5 * np.array([0.0, -math.sin(roll)])             # mean of level and tilted
    acc = axis * v.thrust_coefficient * v.input_scale_rad2_s2 * float(np.sum(u_prev)) / v.mass_kg
    vel = acc * PERIOD_S
    # and held where the brake would stop it (no obstacles on track-A): ahead along that
    # velocity by the stopping distance, the forward acceleration of the tilt included
    speed = float(np.linalg.norm(vel))
    stop = Clearance.stopping_distance_m(speed, v.gravity_m_s2 * math.tan(abs(roll)))
    # (planned on the position brought to now: the displacement is the stop alone; the
    # 0.5 a dt^2 this route once added was within the tolerance at the hold's old
    # displacement weight of 2, not at 20)
    disp = -vel / speed * stop
    reg = LevelRegulator(v, PERIOD_S)
    u = reg.command(RegulatorInput(TILTED_Q, TILTED_RATES, np.array([*vel, 0.0]), -0.2, disp))
    w = wire_speeds(link.sent[i_text + 1], scenario.vehicle)
    np.testing.assert_allclose(w, np.sqrt(u * scenario.vehicle.input_scale_rad2_s2),
                               rtol=5e-3, atol=1e-2)
    assert np.ptp(w) > 1.0                 # it corrects the roll: not a symmetric command
    # after level_s (0.5 s) it descends
    while t < 0.75:
        t += PERIOD_S
        autopilot(link, t)
        rec = run(service, clock, k, t)
        k += 1
    assert rec.mode == "descend" and "flightctl descend: levelled" in statustexts(link)


def test_no_attitude_hands_over_and_stops_commanding(scenario, shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    n_commands = len(link.of_type("HIL_ACTUATOR_CONTROLS"))
    t, k = 0.0, 1
    while t < 0.2:                                        # nothing at all from the vehicle
        t += PERIOD_S
        rec = run(service, clock, k, t)
        k += 1
    assert rec.mode == "handover" and service.failsafe.cause is Cause.NO_ATTITUDE
    # valid commands until the estimate went stale, then none at all: no command without a
    # fresh attitude (the last one went out while the estimate was still fresh)
    sent = link.of_type("HIL_ACTUATOR_CONTROLS")[n_commands:]
    assert len(sent) == round(LAST_VALID_S / PERIOD_S)
    land = link.of_type("COMMAND_LONG")
    assert [m.command for m in land] == [mavlink.MAV_CMD_NAV_LAND]
    assert "flightctl handover: no fresh attitude" in statustexts(link)
    # estimates coming back do not resume: the autopilot's failsafe has the vehicle
    for i in range(8):
        t += PERIOD_S
        odometry(link, scenario, 2.0 + i * PERIOD_S)
        rec = run(service, clock, k, t)
        k += 1
    assert rec.mode == "handover" and len(link.of_type("HIL_ACTUATOR_CONTROLS")) == \
        n_commands + len(sent)


def test_frozen_estimate_is_detected_within_three_messages(scenario, shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    x = hover_state(scenario.start)
    odometry(link, scenario, 1.0, x=x)
    run(service, clock, 0, 0.0)
    t, k, recs = 0.0, 1, []
    for i in range(6):
        t += PERIOD_S
        moving = x.copy()
        moving[0] += 0.001 * (i if i < 2 else 2)          # values stop changing after i = 2
        odometry(link, scenario, 1.0 + t, x=moving)
        autopilot(link, t)
        recs.append(run(service, clock, k, t))
        k += 1
    assert [r.estimate for r in recs[:3]] == ["valid"] * 3
    assert recs[4].estimate == "frozen" and recs[4].mode == "level"
    assert service.failsafe.transitions[-1].cause is Cause.ESTIMATE_FROZEN
    # the regulator's dead reckoning keeps the last estimate that changed (i = 2, read in
    # the cycle at 3 periods): a repeat, frozen or not yet, is no new fix
    assert service.degraded.state.odometry.read_s == pytest.approx(3 * PERIOD_S)


def test_recovers_after_n_valid_estimates_and_reinitialises(scenario, shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    t, k = 0.0, 1
    for _ in range(5):                                     # 0.1 s without odometry
        t += PERIOD_S
        autopilot(link, t)
        run(service, clock, k, t)
        k += 1
    assert service.failsafe.mode is Mode.LEVEL
    recs = []
    for i in range(7):
        t += PERIOD_S
        odometry(link, scenario, 1.2 + i * PERIOD_S)
        autopilot(link, t)
        recs.append(run(service, clock, k, t))
        k += 1
    assert [r.mode for r in recs[:4]] == ["level"] * 4
    assert recs[4].reinitialised and recs[4].flight_t_s is None     # 5th: still regulated
    assert recs[5].mode == "nominal" and recs[5].qp_status == "solved"


def test_vehicle_disarming_after_the_descent_disarms_the_service(scenario, shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    t, k = 0.0, 1
    while t < 0.7:
        t += PERIOD_S
        autopilot(link, t)
        rec = run(service, clock, k, t)
        k += 1
    assert rec.mode == "descend"
    link.deliver(link.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                           mavlink.MAV_AUTOPILOT_GENERIC, 0, 0,
                                           mavlink.MAV_STATE_STANDBY))
    rec = run(service, clock, k, t + PERIOD_S)
    assert rec.mode == "disarmed" and not rec.armed
    assert service.failsafe.cause is Cause.VEHICLE_DISARMED


def test_stop_request_while_armed_levels_and_lands_without_recovering(scenario,
                                                                      shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    t, k = 0.0, 0
    for _ in range(3):
        odometry(link, scenario, 1.0 + t)
        autopilot(link, t)
        run(service, clock, k, t)
        t, k = t + PERIOD_S, k + 1
    service.stop()                                         # SIGTERM
    assert service._running                                # not yet: it lands first
    modes = []
    for _ in range(40):                                    # estimates keep coming
        odometry(link, scenario, 1.0 + t)
        autopilot(link, t)
        modes.append(run(service, clock, k, t).mode)
        t, k = t + PERIOD_S, k + 1
    assert modes[0] == "level" and "nominal" not in modes and modes[-1] == "descend"
    assert service.failsafe.cause in (Cause.STOP_REQUESTED, Cause.LEVELLED)
    service.stop()                                         # a second signal: now
    assert not service._running


def test_a_non_finite_controller_command_never_leaves(scenario, shared_controller):
    service, link, clock = make_service(scenario, NanController(shared_controller, 3))
    for k in range(5):
        odometry(link, scenario, 1.0 + k * PERIOD_S)
        autopilot(link, k * PERIOD_S)
        rec = run(service, clock, k, k * PERIOD_S)
    for msg in link.of_type("HIL_ACTUATOR_CONTROLS"):
        assert all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in msg.controls)
    assert service.failsafe.transitions[1].cause is Cause.NON_FINITE_COMMAND
    assert rec.mode == "level" and rec.armed


def statustexts(link):
    return [m.text for m in link.of_type("STATUSTEXT")]


def test_strangers_do_not_move_the_estimate_and_disarm_in_flight_needs_force(
        scenario, shared_controller):
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    odometry(link, scenario, 50.0, src_system=77)          # another system: dropped
    odometry(link, scenario, 1.0 + PERIOD_S)
    rec = run(service, clock, 1, PERIOD_S)
    assert rec.estimate == "valid" and service.tracker.estimate.time_s == pytest.approx(1.02)
    # a plain disarm from the ground station while flying (one unsigned packet with its id
    # dropped the SITL vehicle from 1 m at 5.1 m/s): refused, as PX4 refuses it
    arm_disarm(link, False)
    odometry(link, scenario, 1.0 + 2 * PERIOD_S)
    rec = run(service, clock, 2, 2 * PERIOD_S)
    assert rec.armed and rec.mode == "nominal" and rec.command_rad_s != [0.0] * 4
    ack = link.of_type("COMMAND_ACK")[-1]
    assert (ack.result, ack.target_system) == (mavlink.MAV_RESULT_DENIED, 255)
    assert "COMPONENT_ARM_DISARM denied: flying (force 21196)" in statustexts(link)
    # forced (param2 21196, the operator's emergency stop): the rotors stop
    arm_disarm(link, False, param2=21196.0)
    odometry(link, scenario, 1.0 + 3 * PERIOD_S)
    rec = run(service, clock, 3, 3 * PERIOD_S)
    assert rec.mode == "disarmed" and not rec.armed and rec.command_rad_s == [0.0] * 4
    ack = link.of_type("COMMAND_ACK")[-1]
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.target_system == 255
    assert service.failsafe.mode is Mode.DISARMED


def test_a_forced_disarm_from_a_stranger_is_denied_in_flight(scenario, shared_controller):
    # the emergency stop (param2 21196) passes the in-flight refusal, never the source check
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    arm_disarm(link, False, src_system=77, src_component=190, param2=21196.0)
    odometry(link, scenario, 1.02)
    rec = run(service, clock, 1, PERIOD_S)
    assert rec.armed and rec.mode == "nominal"
    ack = link.of_type("COMMAND_ACK")[-1]
    assert (ack.result, ack.target_system) == (mavlink.MAV_RESULT_DENIED, 77)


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


def test_commands_to_all_components_are_ours_to_all_systems_not(scenario, shared_controller):
    # MAV_COMP_ID_ALL: every component of the system processes it (and answers); the
    # in-flight disarm refusal and the source check hold for it as for a direct command
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    arm_disarm(link, False, target=(1, 0))
    odometry(link, scenario, 1.02)
    rec = run(service, clock, 1, PERIOD_S)
    ack = link.of_type("COMMAND_ACK")[-1]
    assert rec.armed and (ack.result, ack.target_system) == (mavlink.MAV_RESULT_DENIED, 255)
    arm_disarm(link, False, target=(0, 0), param2=21196.0)      # every system: not us
    odometry(link, scenario, 1.04)
    rec = run(service, clock, 2, 2 * PERIOD_S)
    assert rec.armed and len(link.of_type("COMMAND_ACK")) == 1
    arm_disarm(link, False, target=(1, 0), param2=21196.0)      # forced, to all components
    odometry(link, scenario, 1.06)
    rec = run(service, clock, 3, 3 * PERIOD_S)
    ack = link.of_type("COMMAND_ACK")[-1]
    assert not rec.armed and ack.result == mavlink.MAV_RESULT_ACCEPTED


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
    while t < 0.3:           # odometry stops; the autopilot's attitude too after 0.15 s
        t += PERIOD_S
        if t < 0.15:
            autopilot(link, t)
        rec = run(service, clock, k, t)
        states.append((rec.mode, link.heartbeats[-1][0]))
        k += 1
    assert ("level", mavlink.MAV_STATE_CRITICAL) in states
    assert ("handover", mavlink.MAV_STATE_EMERGENCY) in states
    texts = statustexts(link)
    assert "flightctl nominal: armed" in texts
    assert "flightctl level: estimate stale" in texts
    assert "flightctl handover: no fresh attitude" in texts
    sev = {m.text: m.severity for m in link.of_type("STATUSTEXT")}
    assert sev["flightctl handover: no fresh attitude"] == mavlink.MAV_SEVERITY_EMERGENCY


def test_an_estimator_reset_reinitialises_the_controller_at_the_new_estimate(
        scenario, shared_controller):
    # probe 4 at the service: time near 0 and reset_counter + 1 keeps the vehicle flying
    service, link, clock = make_service(scenario, shared_controller)
    for k in range(3):
        odometry(link, scenario, 5.0 + k * PERIOD_S)
        run(service, clock, k, k * PERIOD_S)
    moved = np.array(scenario.start) + [0.3, 0.0, 0.0]     # the reset moved the estimate
    # the new counter's stream is held until it has run alone for RESET_CONFIRM_S
    # (0.035 s, 3 messages, one read per cycle): meanwhile the old estimate is still fresh
    # and flown, and the confirming message (the third cycle) re-initialises the controller
    recs = []
    for k in range(3, 6):
        odometry(link, scenario, 0.001 + (k - 3) * PERIOD_S, position=moved, reset_counter=1)
        recs.append(run(service, clock, k, k * PERIOD_S))
    assert [(r.estimate, r.mode, r.reinitialised) for r in recs[:2]] == [
        ("valid", "nominal", False)] * 2
    assert service.tracker.gate.reject_counts[RejectReason.RESET_UNCONFIRMED] == 2
    rec = recs[2]
    assert rec.estimate == "valid" and rec.mode == "nominal" and rec.reinitialised
    assert rec.position == pytest.approx(list(moved), abs=1e-6)
    # the controller plans from there: its (shifted) linearisation starts near the new
    # estimate, not near the old one 0.3 m away
    assert abs(service.controller.rti.x_bar[0][0] - moved[0]) < 0.05
    odometry(link, scenario, 0.061, position=moved, reset_counter=1)
    rec = run(service, clock, 6, 6 * PERIOD_S)
    assert rec.estimate == "valid" and rec.mode == "nominal" and not rec.reinitialised


def test_an_implausible_estimate_reaches_nothing(scenario, shared_controller):
    # probe 1 at the service: |r| = 1e30 is rejected, held, and the next good one flies on
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    odometry(link, scenario, 1.02, position=[1e30, 0.0, 1.0])
    autopilot(link, PERIOD_S)
    rec = run(service, clock, 1, PERIOD_S)
    assert rec.estimate == "invalid" and rec.mode == "level" and rec.qp_status is None
    assert service.tracker.gate.reject_counts[RejectReason.IMPLAUSIBLE] == 1
    odometry(link, scenario, 1.04)
    rec = run(service, clock, 2, 2 * PERIOD_S)
    assert rec.estimate == "valid" and rec.mode == "nominal" and rec.qp_status == "solved"


def test_qp_failures_hand_the_same_cycle_to_the_regulator(scenario, shared_controller):
    from flightctl.qp import SolveStatus

    class FailingQP:                       # a real controller whose QP "fails" from call 2
        def __init__(self, inner):
            self._inner, self.calls = inner, 0

        def feedback(self, x, t, deadline=None, measured_s=None):
            self.calls += 1
            return self._inner.feedback(x, t, deadline)

        @property
        def last_status(self):
            return self._inner.last_status if self.calls < 2 else SolveStatus.MAX_ITER

        def __getattr__(self, name):
            return getattr(self._inner, name)

    service, link, clock = make_service(scenario, FailingQP(shared_controller))
    t, k, recs = 0.0, 0, []
    for _ in range(service.controller.N + 2):
        odometry(link, scenario, 1.0 + t)
        autopilot(link, t)
        recs.append(run(service, clock, k, t))
        t, k = t + PERIOD_S, k + 1
    to_level = next(tr for tr in service.failsafe.transitions if tr.new is Mode.LEVEL)
    assert to_level.cause is Cause.QP_FALLBACK_EXHAUSTED
    first_level = next(r for r in recs if r.mode == "level")
    # the cycle whose QP failed the N-th time already sends the regulator's command
    assert first_level.qp_status == "max_iter_reached"
    assert all(w > 0 for w in first_level.command_rad_s)


def test_the_cycle_log_has_the_slack_of_each_limit(scenario, shared_controller):
    """An estimate below the floor margin (0.3 m): no plan can hold the height row at the
    first stage, so its slack is at least what one step can climb short of the margin; every
    other limit holds (slack 0). The record carries it per limit into the JSON line."""
    service, link, clock = make_service(scenario, shared_controller)
    low = np.array(scenario.start, dtype=float)
    low[2] = 0.05
    odometry(link, scenario, 1.0, position=low)
    rec = run(service, clock, 1, PERIOD_S)
    assert rec.qp_status == "solved"
    env = scenario.envelope
    assert set(rec.slack) == set(shared_controller.rti.constraint.labels)
    # one stage at most climbs v_max * dt: the height row of x_1 is short by the rest
    dt = scenario.controller.dt_s
    short_m = env.floor_z_m + env.floor_margin_m - low[2] - env.max_speed_vertical_m_s * dt
    assert rec.slack["height"] >= short_m - 1e-6
    assert all(v <= 1e-6 for k, v in rec.slack.items() if k != "height"), rec.slack
    logged = json.loads(rec.to_json())
    assert logged["slack"] == pytest.approx(rec.slack)


def test_a_qp_too_slow_for_the_cycle_budget_ends_as_a_counted_fallback(scenario):
    """The soft QP made endless on purpose (a tolerance it cannot reach, 10^6 outer
    iterations, its hard-first attempt cut to one): with the budget the cycle's solve ends
    as DEADLINE, FALLBACK flies the shifted solution, and the failure is counted."""
    controller = make_controller("st-mpc", scenario, period_s=PERIOD_S)
    service, link, clock = make_service(scenario, controller)
    t, k = 0.0, 0
    for _ in range(5):                           # armed, nominal, costs measured
        odometry(link, scenario, 1.0 + t)
        rec = run(service, clock, k, t)
        t, k = t + PERIOD_S, k + 1
    assert rec.mode == "nominal" and rec.qp_status == "solved"
    solver = controller.rti.solver
    solver.hard.qp.settings.max_iter = 1
    solver.qp.settings.eps_abs = 1e-300
    solver.qp.settings.max_iter = 10**6
    service.budget_s = service.cfg.cycle_budget_s          # the default: 0.9 of the period
    odometry(link, scenario, 1.0 + t, x=hover_state(scenario.start) + np.r_[
        np.zeros(3), 0.4, -0.3, 0.2, np.zeros(7)])
    rec = run(service, clock, k, t)
    assert rec.qp_status == "deadline" and rec.mode == "fallback"
    assert rec.qp_iterations < 10**6     # cut by its cap (or not started: no room left)
    assert service.extra_summary()["qp over budget"] == 1
    w = wire_speeds(link.of_type("HIL_ACTUATOR_CONTROLS")[-1], scenario.vehicle)
    assert np.all(np.isfinite(w)) and np.all(w > 0)


def test_bad_odometry_from_another_component_does_not_invalidate_the_estimate(
        scenario, shared_controller):
    """A spoofed NaN ODOMETRY from component 2 of the vehicle's system is rejected and
    counted; the vehicle's own stream (component 1) stays valid and flies; the same from
    component 1 makes the estimate invalid (LEVEL)."""
    service, link, clock = make_service(scenario, shared_controller)
    odometry(link, scenario, 1.0)
    run(service, clock, 0, 0.0)
    bad = encode_odometry(link.mav, 1.03, hover_state(scenario.start))
    bad.x = math.nan
    odometry(link, scenario, 1.02)
    link.deliver(bad, src_system=1, src_component=2)
    autopilot(link, PERIOD_S)
    rec = run(service, clock, 1, PERIOD_S)
    assert rec.estimate == "valid" and rec.mode == "nominal" and rec.qp_status == "solved"
    assert service.tracker.gate.reject_counts[RejectReason.NON_FINITE] == 1
    odometry(link, scenario, 1.04)
    link.deliver(bad, src_system=1, src_component=1)
    autopilot(link, 2 * PERIOD_S)
    rec = run(service, clock, 2, 2 * PERIOD_S)
    assert rec.estimate == "invalid" and rec.mode == "level"


class DeadlineSpy:
    """Wraps a real controller; keeps the deadline of each feedback (None: none)."""

    def __init__(self, inner):
        self._inner, self.deadlines = inner, []

    def feedback(self, x, t, deadline=None, measured_s=None):
        self.deadlines.append(None if deadline is None else deadline.at_s)
        return self._inner.feedback(x, t, deadline)

    def __getattr__(self, name):
        return getattr(self._inner, name)


def test_the_feedback_gets_the_budget_less_the_measured_reserve(scenario):
    """The budget's rule on a perf clock that stands still (`flightctl.deadline`): the
    first feedback after the arming initialisation may use the whole budget; later ones
    the budget less the 0.98 quantile of the measured work after the feedback (one slow
    cycle in 64 does not move it, two do)."""
    from flightctl.deadline import COST_WINDOW, WorkCost

    class Measured(WorkCost):        # what the cycles measure is set by the test
        def add(self, cost_s):
            pass

    spy = DeadlineSpy(make_controller("st-mpc", scenario, period_s=PERIOD_S))
    service, link, clock = make_service(scenario, spy)
    clock.perf_s = lambda: 100.0
    budget_s = 0.018
    service.budget_s = budget_s
    t, k = 0.0, 0

    def cycle():
        nonlocal t, k
        odometry(link, scenario, 1.0 + t)
        rec = run(service, clock, k, t)
        t, k = t + PERIOD_S, k + 1
        return rec

    assert cycle().reinitialised                           # armed: initialised in the cycle
    assert spy.deadlines[-1] == pytest.approx(100.0 + budget_s)
    reserve = Measured()
    for _ in range(COST_WINDOW - 1):
        WorkCost.add(reserve, 2e-3)
    WorkCost.add(reserve, 9e-3)
    service._after_feedback = reserve
    solves = Measured()              # a feedback's median time: its share (2x) fits
    WorkCost.add(solves, 1e-4)
    service._feedback = solves
    cycle()                                                # plans the next with it
    rec = cycle()
    assert rec.mode == "nominal" and rec.qp_status == "solved"
    assert spy.deadlines[-1] == pytest.approx(100.0 + budget_s - 2e-3)
    WorkCost.add(reserve, 9e-3)                            # 2 of 64: above the 0.98 quantile
    cycle()
    cycle()
    assert spy.deadlines[-1] == pytest.approx(100.0 + budget_s - 9e-3)


class Preempted:
    """Wraps a real controller; the perf clock jumps 40 ms the moment each feedback is
    called (the process preempted after its deadline was made, before its QP started)."""

    def __init__(self, inner):
        self._inner, self.perf_s = inner, [100.0]

    def feedback(self, x, t, deadline=None, measured_s=None):
        self.perf_s[0] += 0.040
        return self._inner.feedback(x, t, deadline)

    def __getattr__(self, name):
        return getattr(self._inner, name)


def test_a_feedback_preempted_before_its_solve_still_gets_its_share(scenario):
    """The feedback's share of the budget is thread CPU time: a preemption that ends past
    the cycle's budget (40 ms on an 18 ms budget) does not make the solve fail (it did on
    a wall-clock share: the one FALLBACK of a 30 s bench, 0 QP iterations)."""
    preempted = Preempted(make_controller("st-mpc", scenario, period_s=PERIOD_S))
    service, link, clock = make_service(scenario, preempted)
    clock.perf_s = lambda: preempted.perf_s[0]
    service.budget_s = service.cfg.cycle_budget_s
    t = 0.0
    for k in range(6):
        odometry(link, scenario, 1.0 + t)
        rec = run(service, clock, k, t)
        t += PERIOD_S
        assert rec.mode == "nominal" and rec.qp_status == "solved", k
    assert service.deadline_failures == 0
