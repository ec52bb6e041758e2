"""Pre-warming (`realtime.prewarm_every_s`): the controller initialised for arming in the
air while disarmed, so that the arming cycle only solves. Judged against a service with
pre-warming off, which initialises inside its arming cycle as before: the same commands,
one initialisation fewer inside the armed cycles."""

import numpy as np
import pytest
from test_service_cycle import PERIOD_S, FakeLink, arm_disarm, odometry, run, wire_speeds

from flightctl import load_scenario, make_controller
from flightctl.config import ConfigError
from flightctl.model import hover_state
from flightctl.rotors import RotorUnits
from flightctl.service.clock import VirtualClock
from flightctl.service.commands import CommandHandler
from flightctl.service.config import RealtimeConfig, ServiceConfig, load_service_config
from flightctl.service.estimate import EstimateTracker, plausibility_from
from flightctl.service.failsafe import Failsafe
from flightctl.service.loop import Service, ServiceParts
from flightctl.service.output import CommandOutput
from flightctl.service.phases import FlightPhases
from hw_interface.actuators import ActuatorOutput
from hw_interface.odometry import OdometryFilter


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("track-A")


def make(scenario, prewarm_every_s, arm):
    cfg = ServiceConfig(scenario="track-A", rate_hz=1 / PERIOD_S,
                        realtime=RealtimeConfig(prewarm_every_s=prewarm_every_s))
    clock, link = VirtualClock(), FakeLink()
    v = scenario.vehicle
    controller = make_controller("mpc", scenario, period_s=PERIOD_S)
    inits = []
    initialize = controller.initialize

    def counted(x0, t0, **kw):
        inits.append(np.array(x0))
        return initialize(x0, t0, **kw)

    controller.initialize = counted
    fc = cfg.failsafe
    parts = ServiceParts(
        controller=controller, link=link,
        tracker=EstimateTracker(OdometryFilter(1, plausibility=plausibility_from(
            cfg.estimate, v)), fc.stale_after_s, clock.now_s, fc.freeze_repeats),
        failsafe=Failsafe(cfg.failsafe, controller.N, v.hover_input),
        output=CommandOutput(RotorUnits.of(v), ActuatorOutput()), clock=clock,
        commands=CommandHandler(link, 1, 191, cfg.link.command_sources),
        initial_state=hover_state(scenario.start),
        phases=FlightPhases(cfg.phases, scenario, v.hover_input))
    service = Service(cfg, parts, arm=arm, rt_apply=lambda _cfg: {})
    service.budget_s = None   # independent of this machine's speed (as test_service_cycle)
    service.start()
    return service, link, clock, inits


def fly(scenario, service, link, clock, x, cycles, arm_at=None):
    """`cycles` cycles on the estimate x (13,) held still until armed (a vehicle on its
    stand), then drifting 0.1 mm a cycle (not a frozen estimator): the same inputs for
    each service compared; the records and the wire's speeds."""
    out = []
    x = np.array(x, dtype=float)
    for k in range(cycles):
        if out and out[-1][0].armed:
            x[0] += 1e-4
        odometry(link, scenario, 1.0 + k * PERIOD_S, x=x)
        if k == arm_at:
            arm_disarm(link, True)
        rec = run(service, clock, k, k * PERIOD_S)
        out.append((rec, wire_speeds(link.of_type("HIL_ACTUATOR_CONTROLS")[-1],
                                     scenario.vehicle)))
    return out


def test_arming_on_the_stand_at_the_start_pose_solves_without_initialising(scenario):
    x = hover_state(scenario.start)               # what the SITL's stand sends
    cold, cold_link, cold_clock, cold_inits = make(scenario, 0.0, arm=True)
    warm, warm_link, warm_clock, warm_inits = make(scenario, 0.5, arm=True)
    before = len(warm_inits)
    assert before == 2                            # start: the full one, then the arming's
    cold_out = fly(scenario, cold, cold_link, cold_clock, x, 4)
    warm_out = fly(scenario, warm, warm_link, warm_clock, x, 4)
    assert cold_out[0][0].armed and cold_out[0][0].reinitialised
    assert warm_out[0][0].armed and not warm_out[0][0].reinitialised
    assert len(warm_inits) == before              # no initialisation in any armed cycle
    assert len(cold_inits) == 2                   # start, and inside the arming cycle
    for (rc, wc), (rw, ww) in zip(cold_out, warm_out, strict=True):
        assert rc.qp_status == rw.qp_status == "solved"
        np.testing.assert_allclose(ww, wc, rtol=0, atol=1e-6)   # rad/s
        # the same computation on the same history: equal up to numpy's and ProxQP's
        # run-to-run alignment noise (7.2e-10 rad/s, commands_equal.py)
        np.testing.assert_allclose(rw.command_rad_s, rc.command_rad_s, rtol=0, atol=1e-8)


def test_disarmed_on_a_stand_elsewhere_prewarms_once_and_arms_warm(scenario):
    x = hover_state(np.add(scenario.start, [0.5, -0.3, 0.4]))    # not the start pose
    cold, cold_link, cold_clock, _ = make(scenario, 0.0, arm=False)
    warm, warm_link, warm_clock, inits = make(scenario, 0.5, arm=False)
    before = len(inits)
    cold_out = fly(scenario, cold, cold_link, cold_clock, x, 40, arm_at=30)
    warm_out = fly(scenario, warm, warm_link, warm_clock, x, 40, arm_at=30)
    assert len(inits) == before + 1               # one pre-warm: the estimate repeats
    np.testing.assert_allclose(inits[-1], x, atol=1e-6)   # as decoded (float32)
    armed = [i for i, (r, _) in enumerate(warm_out) if r.armed]
    assert armed[0] == 30 and not warm_out[30][0].reinitialised
    assert cold_out[30][0].armed and cold_out[30][0].reinitialised
    # not bit-identical here: the start's pre-warm at the start pose came first, and the
    # QP's equilibration is reused from the QPs solved before (`flightctl.qp`), so the
    # solves agree to the QP's tolerance (measured up to 6e-3 rad/s in this saturated
    # manoeuvre: the mission starts 0.7 m away)
    for (rc, wc), (rw, ww) in zip(cold_out[30:], warm_out[30:], strict=True):
        assert rc.qp_status == rw.qp_status == "solved"
        np.testing.assert_allclose(ww, wc, rtol=0, atol=0.02)   # rad/s


def test_an_estimate_that_moved_since_the_prewarm_initialises_in_the_arming_cycle(scenario):
    warm, link, clock, inits = make(scenario, 0.5, arm=True)
    x = hover_state(scenario.start)
    x[0] += 0.01                                  # 1 cm from the pre-warmed start pose
    rec, _ = fly(scenario, warm, link, clock, x, 1)[0]
    assert rec.armed and rec.reinitialised and rec.qp_status == "solved"
    np.testing.assert_allclose(inits[-1], x, atol=1e-6)   # as decoded (float32)


def test_prewarm_every_s_is_checked_with_its_key_and_range():
    with pytest.raises(ConfigError, match=r"realtime\.prewarm_every_s: expected a number "
                                          r"in \[0\.0, 60\.0\] \(s\), got -1"):
        load_service_config("config/flightctl.yaml", **{"realtime.prewarm_every_s": -1})
