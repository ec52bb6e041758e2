"""Parameter estimation in the service (`serve --estimate`), judged on the plant's true p.

* The estimator's samples with latency: the command sent after an estimate takes effect
  later (`CommandTimeline`, two input segments); data from the model with that switch.
* `Service.cycle` with a fake link and clock against the real plant (`sitl.plant.Plant`):
  the estimate converges to the plant's p from the commands on the wire; a lost odometry
  (LEVEL, the failsafe's regulator flies) pauses it, the estimate survives the recovery.
* Two real processes (`flightctl sitl --lockstep --with-serve --estimate --noise`).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightctl import load_scenario, make_controller
from flightctl.config import EstimationConfig
from flightctl.estimation import CommandTimeline, ParameterEstimator, make_estimator
from flightctl.model import continuous_dynamics, hover_state
from flightctl.rotors import RotorUnits
from flightctl.service.adaptive import EstimatorFeed
from flightctl.service.clock import VirtualClock
from flightctl.service.commands import CommandHandler
from flightctl.service.config import ServiceConfig
from flightctl.service.degraded import DegradedMode
from flightctl.service.estimate import EstimateTracker, plausibility_from
from flightctl.service.failsafe import Failsafe
from flightctl.service.loop import Service, ServiceParts
from flightctl.service.output import CommandOutput
from hw_interface.actuators import ActuatorOutput
from hw_interface.autopilot import encode_attitude_quaternion, encode_vfr_hud
from hw_interface.odometry import OdometryFilter, encode_odometry
from sitl.plant import Plant

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_service_cycle import FakeLink, wire_speeds  # noqa: E402
from test_sitl_flight import free_port  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SCENARIO = load_scenario("track-A")
VEHICLE = SCENARIO.vehicle
PERIOD_S = 0.02
DP = np.array([0.02, -0.02, 0.0, 0.1])
P_TRUE = np.array(VEHICLE.nominal_params) + DP


def _rk4(f, x, u, p, h):
    k1 = np.array(f(x, u, p)).ravel()
    k2 = np.array(f(x + h / 2 * k1, u, p)).ravel()
    k3 = np.array(f(x + h / 2 * k2, u, p)).ravel()
    k4 = np.array(f(x + h * k3, u, p)).ravel()
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_latency_is_modelled_by_the_command_timeline():
    """Data: the command of each sample takes effect 7 ms after its estimate was measured
    (the previous one holds until then), the model's own dynamics with the true p, a
    rocking hover. The timeline's two-segment samples recover p exactly; taking the
    command as in effect at once (the sim's assumption) does not."""
    from test_estimation import _stabiliser

    f = continuous_dynamics(VEHICLE)
    delay = 0.007
    rng = np.random.default_rng(2)
    x, u_prev = hover_state([0.0, 0.0, 1.0]), None
    data = []
    for k in range(150):
        u = _stabiliser(x, P_TRUE, rng, amp=0.1, tilt_rad=0.2 * np.sin(k * 0.1))
        u_prev = u if u_prev is None else u_prev
        x_next = _rk4(f, _rk4(f, x, u_prev, P_TRUE, delay), u, P_TRUE, PERIOD_S - delay)
        data.append((x, u, k * PERIOD_S))
        x, u_prev = x_next, u
    errors = {}
    for modelled in (True, False):
        est = ParameterEstimator(VEHICLE, PERIOD_S, SCENARIO.controller.param_deviation_max,
                                 EstimationConfig(enabled=True))
        est.jump_threshold = np.inf
        timeline = CommandTimeline(2.5 * PERIOD_S)
        for xk, uk, tk in data:
            sample = timeline.estimate(xk, tk)
            timeline.command(uk, tk + (delay if modelled else 0.0))
            if sample is not None:
                est.update(sample.x, sample.u, sample.x_next, sample.interval_s,
                           sample.u_prev, sample.switch_s)
        errors[modelled] = np.abs(est.p_hat - P_TRUE)
        if modelled:
            assert timeline.skipped == 1      # the first: no command known at its start
    assert np.all(errors[True][[0, 1]] < 1e-5) and errors[True][3] < 1e-4, errors[True]
    assert errors[False][3] > 10 * errors[True][3] + 1e-3, errors


def test_timeline_pairs_on_the_estimates_clock():
    tl = CommandTimeline(0.05)
    u1, u2, u3 = np.full(4, 1.0), np.full(4, 2.0), np.full(4, 3.0)
    x = np.zeros(13)
    assert tl.estimate(x, 0.0) is None                     # nothing to pair yet
    tl.command(u1, 0.0)
    s = tl.estimate(x, 0.025)                              # 25 ms later (200 Hz odometry)
    assert s.interval_s == pytest.approx(0.025) and np.all(s.u == u1) and s.u_prev is None
    tl.command(u2, 0.030)                                  # in effect 5 ms after
    s = tl.estimate(x, 0.065)                              # 40 ms: a repeated cycle
    assert np.all(s.u_prev == u1) and np.all(s.u == u2) and s.switch_s == pytest.approx(0.005)
    tl.command(u3, 0.070)
    tl.command(u1, 0.080)                                  # two changes inside: not taken
    assert tl.estimate(x, 0.1) is None and tl.skipped == 1
    assert tl.estimate(x, 0.2) is None                     # too long an interval
    tl.reset()
    assert tl.estimate(x, 0.22) is None                    # a new chain


def _service(**settings):
    cfg = ServiceConfig(scenario="track-A", rate_hz=1 / PERIOD_S, estimation=True)
    clock, link = VirtualClock(), FakeLink()
    ctrl = make_controller("st-mpc", SCENARIO, period_s=PERIOD_S,
                           **{"estimation.enabled": True, **settings})
    cc = ctrl.scenario.controller
    ec = cfg.estimate
    ctrl.use_estimator(make_estimator(VEHICLE, PERIOD_S, cc.param_deviation_max,
                                      cc.estimation, ec.noise_std, ec.command_timing_std_s,
                                      ec.outlier_probability))
    fc = cfg.failsafe
    parts = ServiceParts(
        controller=ctrl, link=link,
        tracker=EstimateTracker(OdometryFilter(1, plausibility=plausibility_from(ec, VEHICLE)),
                                fc.stale_after_s, clock.now_s, fc.freeze_repeats),
        failsafe=Failsafe(fc, ctrl.N, VEHICLE.hover_input),
        output=CommandOutput(RotorUnits.of(VEHICLE), ActuatorOutput()), clock=clock,
        commands=CommandHandler(link, 1, 191, cfg.link.command_sources),
        initial_state=hover_state(SCENARIO.start),
        degraded=DegradedMode(VEHICLE, PERIOD_S, fc.attitude_fresh_s, fc.height_fresh_s,
                              fc.velocity_young_s),
        estimator_feed=EstimatorFeed(ec.latency_s))
    service = Service(cfg, parts, arm=True, rt_apply=lambda _cfg: {})
    ctrl.initialize(hover_state(SCENARIO.start), 0.0)
    return service, link, clock, ctrl


def test_service_estimates_from_the_commands_on_the_wire_and_pauses_in_the_failsafe():
    service, link, clock, ctrl = _service()
    plant = Plant(VEHICLE, PERIOD_S, hover_state(SCENARIO.start), DP, 0.0)
    units = RotorUnits.of(VEHICLE)
    gap = range(60, 64)                     # odometry lost for 4 cycles (80 ms): LEVEL
    modes, estimates = [], []
    for k in range(160):
        t = k * PERIOD_S
        clock.set(t)
        if k not in gap:
            link.deliver(encode_odometry(link.mav, t, plant.x))
        q, w = plant.x[6:10], plant.x[10:13]
        link.deliver(encode_attitude_quaternion(link.mav, t, q, w))
        link.deliver(encode_vfr_hud(link.mav, float(plant.x[2]), float(plant.x[5])))
        rec = service.cycle(k, t, t)
        modes.append(rec.mode)
        if k == gap.start - 1:
            before_gap = ctrl.estimator.p_hat.copy()
        msg = link.of_type("HIL_ACTUATOR_CONTROLS")[-1]
        u = units.input_from_speeds(wire_speeds(msg, VEHICLE)) if rec.armed else None
        estimates.append(ctrl.estimator.p_hat.copy())
        assert plant.step(u if u is not None else np.full(4, VEHICLE.hover_input)).event is None
    assert "level" in modes and modes[-1] == "nominal"       # the failsafe flew, recovered
    feed = service.parts.estimator_feed
    assert feed.paused_cycles >= 1
    err_before = np.abs(before_gap - P_TRUE)
    assert np.all(err_before[[0, 1]] <= 0.005) and err_before[3] <= 0.02, err_before
    # paused, not reset: the estimate after the gap starts where it was, and stays right
    i_back = next(i for i, m in enumerate(modes) if i > gap.stop and m == "nominal")
    assert np.allclose(estimates[i_back - 1], estimates[gap.start], atol=1e-6)
    err = np.abs(ctrl.estimator.p_hat - P_TRUE)
    assert np.all(err[[0, 1]] <= 0.002) and err[3] <= 0.01, err
    assert ctrl.estimator.jumps == 0
    summary = service.extra_summary()["estimation"]
    assert summary["paused cycles (failsafe)"] == feed.paused_cycles



def test_the_service_takes_the_first_sample_in_cycle_1s_feedback():
    """`estimation.first_sample_feedback: model` in the service: cycle 1's QP is solved at
    the estimate of the first sample (x_0, u_0, x_1), timed on the estimates' clock. The
    judge is a second estimator of the same configuration fed the states the service read
    and the command on the wire (the service's own flights are not repeatable to the bit:
    its solves have real-time deadlines)."""
    service, link, clock, ctrl = _service(**{"estimation.first_sample_feedback": "model"})
    plant = Plant(VEHICLE, PERIOD_S, hover_state(SCENARIO.start), DP, 0.0)
    units = RotorUnits.of(VEHICLE)
    solved_p, solves, states, commands = [], [], [], []
    solve = ctrl.rti.solve

    def recording_solve(*args, **kwargs):
        solves.append(ctrl.rti.linearisation.p_in[0].copy())
        return solve(*args, **kwargs)

    ctrl.rti.solve = recording_solve
    for k in range(3):
        t = k * PERIOD_S
        clock.set(t)
        link.deliver(encode_odometry(link.mav, t, plant.x))
        link.deliver(encode_attitude_quaternion(link.mav, t, plant.x[6:10], plant.x[10:13]))
        link.deliver(encode_vfr_hud(link.mav, float(plant.x[2]), float(plant.x[5])))
        assert service.cycle(k, t, t).armed
        solved_p.append(solves[-1])           # the feedback's (arming also initialises)
        states.append(np.array(service.parts.tracker.estimate.x))
        msg = link.of_type("HIL_ACTUATOR_CONTROLS")[-1]
        commands.append(units.input_from_speeds(wire_speeds(msg, VEHICLE)))
        plant.step(commands[-1])
    nominal = np.array(VEHICLE.nominal_params)
    np.testing.assert_array_equal(solved_p[0], nominal)      # no sample exists in cycle 0
    cc, ec = ctrl.scenario.controller, service.cfg.estimate
    judge = make_estimator(VEHICLE, PERIOD_S, cc.param_deviation_max, cc.estimation,
                           ec.noise_std, ec.command_timing_std_s, ec.outlier_probability)
    judge.update(states[0], commands[0], states[1])
    np.testing.assert_allclose(solved_p[1], judge.p_hat, rtol=0, atol=1e-12)
    assert solved_p[1][3] > nominal[3] + 0.05                # it has seen the heavier vehicle
    # the sample is not taken again in the preparation: the next one is (x_1, u_1, x_2)
    judge.update(states[1], commands[1], states[2])
    np.testing.assert_allclose(ctrl.estimator.p_hat, judge.p_hat, rtol=0, atol=1e-12)


def test_the_feed_gives_the_estimator_no_sample_taken_on_the_ground():
    """A cycle whose estimate is on or just above the floor (the loop asks the flight
    phases, `near_ground`) pauses the estimator as a failsafe command does, counted apart;
    an airborne cycle after it is observed again (the sample starts anew from there)."""
    class Controller:
        estimator = object()

        def __init__(self):
            self.gaps, self.observed_at = 0, []

        def estimation_gap(self):
            self.gaps += 1

        def observed(self, measured_s, u_sent, effective_s):
            self.observed_at.append(measured_s)

    class Estimate:
        time_s = 1.0

    ctrl, feed = Controller(), EstimatorFeed(0.0)
    feed.after_send(ctrl, True, Estimate(), 1.0, 1.0, np.zeros(4), failsafe_flew=False,
                    on_ground=True)
    assert ctrl.gaps == 1 and ctrl.observed_at == []
    assert feed.ground_cycles == 1 and feed.paused_cycles == 0
    feed.after_send(ctrl, True, Estimate(), 1.0, 1.0, np.zeros(4), failsafe_flew=False)
    assert ctrl.gaps == 1 and ctrl.observed_at == [1.0]

def test_two_processes_lockstep_with_noise(tmp_path):
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    log = tmp_path / "serve.jsonl"
    run = subprocess.run(
        [sys.executable, "-m", "flightctl.cli", "sitl", "--scenario", "track-A", "--lockstep",
         "--with-serve", "--estimate", "--noise", "0.002", "0.01", "0.001", "0.01",
         "--dp", *map(str, DP), "--duration", "2.5", "--connect", f"udpout:127.0.0.1:{port}",
         "--serve-log", str(log), "--serve-config", str(REPO / "config" / "flightctl.yaml")],
        env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "--odometry-noise 0.002 0.01 0.001 0.01" in run.stdout   # told its noise
    cycles = [json.loads(line) for line in log.read_text().splitlines()
              if line.startswith('{"k"')]
    est = [c for c in cycles if c["p_hat"] is not None]
    assert len(est) >= 120
    err = np.abs(np.array(est[-1]["p_hat"]) - P_TRUE)
    std = np.array(est[-1]["p_std"])
    assert np.all(err[[0, 1]] <= 0.005) and err[3] <= 0.02, err    # the targets
    assert np.all(err[[0, 1, 3]] <= 4 * std[[0, 1, 3]] + 1e-9), (err, std)


def test_the_vehicles_own_failsafe_pauses_the_estimator():
    from hw_interface._mavlink import mavlink

    service, link, clock, ctrl = _service()
    plant = Plant(VEHICLE, PERIOD_S, hover_state(SCENARIO.start), DP, 0.0)
    units = RotorUnits.of(VEHICLE)

    def heartbeat(status):
        link.deliver(link.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                               mavlink.MAV_AUTOPILOT_GENERIC,
                                               mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0, status))
    p_hats = []
    for k in range(40):
        t = k * PERIOD_S
        clock.set(t)
        if k in (15, 25):
            heartbeat(mavlink.MAV_STATE_CRITICAL if k == 15 else mavlink.MAV_STATE_ACTIVE)
        link.deliver(encode_odometry(link.mav, t, plant.x))
        rec = service.cycle(k, t, t)
        p_hats.append(ctrl.estimator.p_hat.copy())
        u = units.input_from_speeds(wire_speeds(link.of_type("HIL_ACTUATOR_CONTROLS")[-1],
                                                VEHICLE))
        plant.step(u if rec.armed else np.full(4, VEHICLE.hover_input))
    assert service.parts.estimator_feed.paused_cycles == 10
    assert all(np.array_equal(p_hats[k], p_hats[15]) for k in range(15, 26))
    assert not np.array_equal(p_hats[-1], p_hats[25])      # learning again after it


def test_estimation_settings_are_checked(capsys):
    from flightctl.cli import main
    from flightctl.config import ConfigError
    from flightctl.service.config import load_service_config

    cfg = REPO / "config" / "flightctl.yaml"
    with pytest.raises(ConfigError, match="estimate.latency_s"):
        load_service_config(cfg, **{"estimate.latency_s": 5.0})
    with pytest.raises(ConfigError, match="estimate.noise_std"):
        load_service_config(cfg, **{"estimate.noise_std": [0.0, 0.0, 0.0]})
    assert main(["serve", "--estimate", "--odometry-noise", "0", "-1", "0", "0"]) == 2
    assert "--odometry-noise" in capsys.readouterr().err


def test_two_processes_ground_start_learns_in_the_air_only_and_lands(tmp_path):
    """A whole sortie from the ground with estimation, two processes in lockstep, judged on
    the plant (its landing, its true p): the samples taken on the floor (the ground's force
    is not in the model) are not learned from, so the estimate neither jumps nor loses what
    it learned in the air (before the pause: 5 false payload changes, p_std back at the
    prior, docs/results/sortie/estimation-on-ground)."""
    dp = np.array([0.03, -0.02, 0.01, 0.1])
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    plant_log, serve_log = tmp_path / "plant.jsonl", tmp_path / "serve.jsonl"
    run = subprocess.run(
        [sys.executable, "-m", "flightctl.cli", "sitl", "--scenario", "track-A",
         "--ground-start", "--lockstep", "--with-serve", "--estimate", "--dp", *map(str, dp),
         "--connect", f"udpout:127.0.0.1:{port}", "--log", str(plant_log),
         "--serve-log", str(serve_log)],
        env=env, capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stdout + run.stderr
    rows = [json.loads(line) for line in plant_log.read_text().splitlines()]
    summary = rows[-1]["summary"]
    assert summary["outcome"] == "landed" and summary["bad_commands"] == 0
    touchdown = summary["touchdown"]
    assert touchdown["vertical_speed_m_s"] <= 0.4 and touchdown["tilt_deg"] <= 5.0, touchdown
    q = np.array([r["x"][6:10] for r in rows[:-1]])
    tilt_deg = np.degrees(np.arccos(np.clip(1 - 2 * (q[:, 1]**2 + q[:, 2]**2), -1, 1)))
    assert tilt_deg.max() <= 45.0 + 2.0, tilt_deg.max()       # inside the envelope
    estimation = json.loads(serve_log.read_text().splitlines()[-1])["extra"]["estimation"]
    assert estimation["payload changes detected"] == 0 and estimation["outliers ignored"] == 0
    err = np.abs(np.array(estimation["p_hat"]) - (np.array(VEHICLE.nominal_params) + dp))
    assert np.all(err[[0, 1]] <= 0.005) and err[3] <= 0.02, err    # issue 13's targets
    prior_std = np.array(SCENARIO.controller.param_deviation_max)
    assert np.all(np.array(estimation["p_std"]) < 0.1 * prior_std), estimation["p_std"]
    assert estimation["paused cycles (on the ground)"] > 0
