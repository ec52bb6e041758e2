"""Two real processes over loopback UDP, lockstep: `flightctl sitl` + `flightctl serve` fly
track-A for 10 s and track as well as the in-process `flightctl sim`; the service is armed
by MAVLink (COMPONENT_ARM_DISARM from the vehicle side) and its .tlog decodes with
pymavlink's mavlogdump.py."""

import dataclasses
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import flightctl
from sitl.closed_loop import fly

REPO = Path(__file__).resolve().parents[1]
FLIGHT_S = 10.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_lockstep_flight_matches_in_process_and_tlog_decodes(tmp_path):
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cli = [sys.executable, "-m", "flightctl.cli"]
    tlog = tmp_path / "serve.tlog"
    serve = subprocess.Popen(
        cli + ["serve", "--config", str(REPO / "config" / "flightctl.yaml"), "--lockstep",
               "--duration", str(FLIGHT_S), "--device", f"udpin:127.0.0.1:{port}",
               "--tlog", str(tlog), "--log", str(tmp_path / "serve.jsonl")],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sitl = subprocess.run(
        cli + ["sitl", "--scenario", "track-A", "--lockstep", "--send-arm", "--duration",
               str(FLIGHT_S), "--connect", f"udpout:127.0.0.1:{port}",
               "--log", str(tmp_path / "sitl.jsonl")],
        env=env, capture_output=True, text=True, timeout=90)
    out, _ = serve.communicate(timeout=30)
    assert sitl.returncode == 0 and serve.returncode == 0, sitl.stdout + sitl.stderr + out
    summary = json.loads((tmp_path / "sitl.jsonl").read_text().splitlines()[-1])["summary"]
    assert summary["event"] is None and summary["armed_commands"] == int(FLIGHT_S / 0.02)

    scenario = dataclasses.replace(flightctl.load_scenario("track-A"), duration_s=FLIGHT_S)
    reference = fly(scenario, flightctl.make_controller("st-mpc", scenario, period_s=0.02,
                                                        horizon=25))
    rmse, rmse_ref = summary["rmse_to_reference_m"], reference.rmse_to_reference_m
    assert abs(rmse - rmse_ref) <= 0.2 * rmse_ref, (rmse, rmse_ref)

    cycles = [json.loads(line) for line in (tmp_path / "serve.jsonl").read_text().splitlines()
              if line.startswith('{"k"')]
    flown = [c for c in cycles if c["armed"]]
    assert all(c["mode"] == "nominal" and c["qp_status"] == "solved" for c in flown)
    assert not any(c["armed"] for c in cycles[:1]) or cycles[0]["reinitialised"]

    mavlogdump = shutil.which("mavlogdump.py", path=os.path.dirname(sys.executable))
    dump_cmd = ([sys.executable, mavlogdump] if mavlogdump
                else [sys.executable, "-m", "pymavlink.tools.mavlogdump"])
    dump = subprocess.run(dump_cmd + ["--types", "HEARTBEAT,HIL_ACTUATOR_CONTROLS,ODOMETRY",
                                      str(tlog)], capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, MAVLINK20="1"))
    assert dump.returncode == 0, dump.stderr
    for kind in ("HEARTBEAT", "HIL_ACTUATOR_CONTROLS", "ODOMETRY"):
        assert kind in dump.stdout, kind
    assert dump.stdout.count("HIL_ACTUATOR_CONTROLS") >= int(FLIGHT_S / 0.02)


def test_attitude_quaternion_carries_the_attitude_at_its_own_time_stamp():
    """Lockstep, noise-free IMU: each step's ATTITUDE_QUATERNION is the attitude of the
    ODOMETRY with the same time stamp (the plant's state after the step), not the one a
    step before (that flew the service's regulator one period late)."""
    from flightctl.rotors import RotorUnits
    from hw_interface.actuators import encode_hil_actuator_controls
    from hw_interface.autopilot import decode_attitude_quaternion
    from hw_interface.link import MavlinkLink
    from hw_interface.odometry import decode_odometry
    from sitl.vehicle import ImuBaroNoise, SimulatedVehicle

    port = free_port()
    scenario = flightctl.load_scenario("track-A")
    quiet = ImuBaroNoise(0, 0, 0, 0, 0, 0, 0)
    onboard = MavlinkLink(f"udpin:127.0.0.1:{port}", system_id=1, component_id=191)
    vehicle = SimulatedVehicle(scenario, device=f"udpout:127.0.0.1:{port}", lockstep=True,
                               sensors=quiet)
    try:
        vehicle._telemetry(0.0)                 # the onboard side learns the vehicle's address
        _poll(onboard)
        units = RotorUnits.of(scenario.vehicle)
        # asymmetric: the vehicle rolls, so the attitude changes every step
        u = np.array([0.70, 0.80, 0.70, 0.65]) * scenario.vehicle.hover_input / 0.7
        controls = units.controls_from_speeds(units.speeds_from_input(u))
        for k in range(5):
            onboard.send(encode_hil_actuator_controls(onboard.mav, 1000 * (k + 1), controls,
                                                      True))
            deadline = time.monotonic() + 2.0
            while not vehicle._receive(lambda: (vehicle._step_plant(), vehicle._telemetry(0.0))):
                assert time.monotonic() < deadline
            msgs = _poll(onboard)
            odo = next(m for m in msgs if m.get_type() == "ODOMETRY")
            att = next(m for m in msgs if m.get_type() == "ATTITUDE_QUATERNION")
            assert att.time_boot_ms == round(odo.time_usec / 1000)
            q_odo = decode_odometry(odo).x[6:10]
            q_att = decode_attitude_quaternion(att).q_enu_flu
            np.testing.assert_allclose(np.sign(q_att[0]) * q_att, np.sign(q_odo[0]) * q_odo,
                                       atol=1e-5)
            np.testing.assert_allclose(q_odo, vehicle.plant.x[6:10], atol=1e-5)
        assert vehicle.plant.x[10] != 0.0          # it did turn
    finally:
        vehicle.close()
        onboard.close()


def _poll(link, wait_s=1.0):
    import select
    msgs = []
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        if select.select([link.fileno()], [], [], 0.05)[0]:
            msgs += link.poll(256)
        elif msgs:
            return msgs
    return msgs


def test_the_flight_noise_does_not_depend_on_how_long_the_vehicle_waited_on_its_stand():
    """The same armed commands after 0 and after 7 steps on the stand (in lockstep their
    number is the wall time the service took to arm, in 0.2 s steps): the IMU samples of
    the flight, noise included, are the same. Drawn from one generator they were not, and
    a kill at the aperture's gap went through the wall in 3 of 12 otherwise identical
    lockstep flights."""
    from flightctl.rotors import RotorUnits
    from hw_interface.actuators import encode_hil_actuator_controls
    from hw_interface.link import MavlinkLink
    from sitl.vehicle import SimulatedVehicle

    scenario = flightctl.load_scenario("track-A")
    units = RotorUnits.of(scenario.vehicle)
    controls = units.controls_from_speeds(units.speeds_from_input(
        np.array([0.70, 0.80, 0.70, 0.65]) * scenario.vehicle.hover_input / 0.7))
    flights = []
    for stand_steps in (0, 7):
        port = free_port()
        onboard = MavlinkLink(f"udpin:127.0.0.1:{port}", system_id=1, component_id=191)
        vehicle = SimulatedVehicle(scenario, device=f"udpout:127.0.0.1:{port}", lockstep=True)
        try:
            vehicle._telemetry(0.0)
            _poll(onboard)
            for _ in range(stand_steps):
                vehicle._step_plant()
                vehicle._telemetry(0.0)
            samples = []
            for k in range(5):
                onboard.send(encode_hil_actuator_controls(onboard.mav, 1000 * (k + 1),
                                                          controls, True))
                deadline = time.monotonic() + 2.0
                while not vehicle._receive(lambda v=vehicle: (v._step_plant(),
                                                              v._telemetry(0.0))):
                    assert time.monotonic() < deadline
                q, omega = vehicle._imu_sample
                samples.append(np.concatenate([q, omega, vehicle.baro(), vehicle.plant.x]))
            flights.append(np.array(samples))
        finally:
            vehicle.close()
            onboard.close()
    assert np.any(flights[0][:, 0:4] != flights[0][0, 0:4])      # noisy and moving
    np.testing.assert_array_equal(flights[0], flights[1])


def test_lockstep_command_timeout_holds_from_the_first_armed_command():
    """Lockstep: one armed command, then none; the vehicle's failsafe engages once 0.1 s of
    plant time has passed, not after the real-time arming grace of 1 s."""
    from flightctl.rotors import RotorUnits
    from hw_interface.actuators import encode_hil_actuator_controls
    from hw_interface.link import MavlinkLink
    from sitl.vehicle import SimulatedVehicle, VehicleMode

    port = free_port()
    scenario = flightctl.load_scenario("track-A")
    onboard = MavlinkLink(f"udpin:127.0.0.1:{port}", system_id=1, component_id=191)
    vehicle = SimulatedVehicle(scenario, device=f"udpout:127.0.0.1:{port}", lockstep=True)
    try:
        vehicle._telemetry(0.0)
        _poll(onboard)
        units = RotorUnits.of(scenario.vehicle)
        hover = units.controls_from_speeds(units.speeds_from_input(
            np.full(4, scenario.vehicle.hover_input)))
        onboard.send(encode_hil_actuator_controls(onboard.mav, 1000, hover, True))
        deadline = time.monotonic() + 2.0
        while not vehicle._receive(lambda: (vehicle._step_plant(), vehicle._telemetry(0.0))):
            assert time.monotonic() < deadline
        assert vehicle.mode is VehicleMode.OFFBOARD
        steps = 0
        while vehicle.mode is VehicleMode.OFFBOARD:     # the service is gone: steps alone
            vehicle._step_plant()
            steps += 1
            assert steps < 20
        assert vehicle.mode is VehicleMode.FAILSAFE
        assert vehicle.summary.vehicle_reaction_ms == pytest.approx(100.0)
    finally:
        vehicle.close()
        onboard.close()


def test_a_stale_command_is_held_only_while_the_vehicle_is_calm():
    """Lockstep: one full-pitch command, then none. The vehicle does not hold it for its
    0.1 s command timeout (that tilted the aperture flight past 90 deg): once it is older
    than 30 ms with the vehicle pitching faster than 3 rad/s, its own loop flies (level,
    hold height), judged on the plant's truth; a fresh command is followed again."""
    import math

    from flightctl.rotors import RotorUnits
    from flightctl.service.degraded import tilt_rad
    from hw_interface.actuators import encode_hil_actuator_controls
    from hw_interface.link import MavlinkLink
    from sitl.vehicle import SimulatedVehicle, VehicleMode

    port = free_port()
    scenario = flightctl.load_scenario("aperture")
    v = scenario.vehicle
    onboard = MavlinkLink(f"udpin:127.0.0.1:{port}", system_id=1, component_id=191)
    vehicle = SimulatedVehicle(scenario, device=f"udpout:127.0.0.1:{port}", lockstep=True)
    units = RotorUnits.of(v)

    def send(u_model):
        onboard.send(encode_hil_actuator_controls(
            onboard.mav, 1000, units.controls_from_speeds(units.speeds_from_input(
                np.asarray(u_model, float))), True))
        deadline = time.monotonic() + 2.0
        while not vehicle._receive(lambda: (vehicle._step_plant(), vehicle._telemetry(0.0))):
            assert time.monotonic() < deadline

    try:
        vehicle._telemetry(0.0)
        _poll(onboard)
        pitch = [v.input_max, v.input_max, 0.0, v.input_max]    # the aperture's first one
        send(pitch)
        for _ in range(5):                                      # 0.1 s: the timeout
            vehicle._step_plant()
        assert vehicle.mode is VehicleMode.FAILSAFE
        modes = [(m["to"], m["t"]) for m in vehicle.summary.vehicle_modes]
        # from rest the pitch rate passes 3 rad/s in the third step: 60 ms, not 100 ms
        assert modes == [("offboard", 0.0), ("own-loop", pytest.approx(0.06)),
                         ("failsafe", pytest.approx(0.1))], modes
        assert vehicle.summary.vehicle_reaction_ms == pytest.approx(60.0)
        worst = 0.0
        for _ in range(40):                                     # levels (plant's truth)
            vehicle._step_plant()
            worst = max(worst, math.degrees(tilt_rad(vehicle.plant.x[6:10])))
        assert worst < 45.0 and math.degrees(tilt_rad(vehicle.plant.x[6:10])) < 5.0
    finally:
        vehicle.close()
        onboard.close()

    # a fresh command within the timeout is followed again
    port = free_port()
    onboard = MavlinkLink(f"udpin:127.0.0.1:{port}", system_id=1, component_id=191)
    vehicle = SimulatedVehicle(scenario, device=f"udpout:127.0.0.1:{port}", lockstep=True)
    try:
        vehicle._telemetry(0.0)
        _poll(onboard)
        send(pitch)
        for _ in range(3):
            vehicle._step_plant()
        assert vehicle._bridging and vehicle.mode is VehicleMode.OFFBOARD
        hover = np.full(4, v.hover_input)
        send(hover)
        assert not vehicle._bridging and vehicle.mode is VehicleMode.OFFBOARD
        np.testing.assert_allclose(vehicle.u, hover, atol=1e-9)
    finally:
        vehicle.close()
        onboard.close()


@pytest.mark.slow
def test_blackout_at_the_start_of_the_aperture_pitch_up_with_the_fig5_dp_lands(tmp_path):
    """A blackout 0.05 s into the aperture flight with the Fig. 5 dp: the vehicle used to
    hold the controller's full-pitch command for its 0.1 s timeout, past 90 deg of tilt,
    into the wall. Judged on the plant's truth: landed upright, tilt bounded."""
    out = tmp_path / "outcome.json"
    proc = subprocess.run(
        [sys.executable, "-m", "flightctl.cli", "sitl", "--scenario", "aperture",
         "--with-serve", "--lockstep", "--dp", "0.02", "-0.02", "0", "0.05",
         "--fault", "blackout:0.05:100", "--connect", f"udpout:127.0.0.1:{free_port()}",
         "--json", str(out)],
        env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True, text=True,
        timeout=240, cwd=REPO)
    assert out.exists(), proc.stdout[-3000:] + proc.stderr[-3000:]
    rec = json.loads(out.read_text())
    assert rec["outcome"] == "landed", rec
    td = rec["touchdown"]
    assert td["tilt_deg"] <= 20.0 and td["vertical_speed_m_s"] <= 1.0
    assert td["horizontal_speed_m_s"] <= 1.0 and rec["max_tilt_deg_after_fault"] < 45.0
    assert [m["to"] for m in rec["vehicle_modes"]][1:3] == ["own-loop", "failsafe"]
    assert proc.returncode == 0


@pytest.mark.slow
def test_the_service_flies_the_scenarios_controller_like_sim_on_the_aperture_with_the_fig5_dp(
        tmp_path):
    # The two-process service flight (config/flightctl.yaml, `sitl --with-serve`) must fly
    # the scenario's own controller settings (Table IV weights, N, dt), as `flightctl sim`
    # does: the plant's true positions agree sample for sample, and so does the outcome.
    # With this dp (outside E_p) both hit the aperture's wall below the gap at 0.58-0.6 s
    # before the aperture rows held on the approach (aperture_lookahead_s, issue 11); since,
    # both pass the gap (docs/results/envelope/lookahead).
    dp = (0.02, -0.02, 0.0, 0.05)
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    log = tmp_path / "sitl.jsonl"
    sitl = subprocess.run(
        [sys.executable, "-m", "flightctl.cli", "sitl", "--scenario", "aperture",
         "--with-serve", "--lockstep", "--dp", *map(str, dp),
         "--connect", f"udpout:127.0.0.1:{port}", "--log", str(log)],
        env=env, capture_output=True, text=True, timeout=180, cwd=REPO)
    assert log.exists(), sitl.stdout + sitl.stderr
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    flown = {round(r["t"], 3): np.asarray(r["x"][0:3]) for r in rows if "t" in r}
    summary = rows[-1]["summary"]

    scenario = flightctl.load_scenario("aperture")
    sim = fly(scenario, flightctl.make_controller("st-mpc", scenario, period_s=0.02),
              dp=np.asarray(dp))
    assert len(sim.t) >= 25
    worst = max(float(np.linalg.norm(flown[round(t, 3)] - r))
                for t, r in zip(sim.t, sim.r, strict=True))
    assert worst < 0.01, worst
    assert sim.success and summary["event"] is None and sim.failure_reason is None
    assert abs(rows[-2]["t"] - (sim.t[-1] + 0.02)) < 0.03
