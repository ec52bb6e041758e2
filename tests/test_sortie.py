"""Whole sorties over real MAVLink 2 / UDP between real processes: `flightctl serve` with a
ground-station endpoint, `flightctl sitl --ground-start` (the vehicle link) and `flightctl
gcs` (the ground station, system 255 / component 190, on its own port), both peers at
once. Lockstep: a loaded machine slows the flight down but does not change it. Judged from
the plant's true state (the sitl's JSON outcome and its trajectory log)."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_service_bad_input import free_port

from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "flightctl.cli"]
ENV = dict(os.environ, PYTHONPATH=str(REPO))
WALL_LIMIT_S = 400


def _config(tmp_path, scenario="track-A"):
    # a 2 s setpoint timeout: the ground station streams in wall time, the lockstep
    # service counts flight time, which may run faster than the wall clock
    path = tmp_path / "serve.yaml"
    path.write_text(f"scenario: {scenario}\ncontroller: st-mpc\nhorizon: 25\nrate_hz: 50\n"
                    "phases:\n  setpoint_timeout_s: 2.0\n")
    return path


def _fly(tmp_path, steps, scenario="track-A"):
    vehicle_port, gcs_port = free_port(), free_port()
    out = tmp_path / "outcome.json"
    log = tmp_path / "plant.jsonl"
    serve = subprocess.Popen(
        CLI + ["serve", "--config", str(_config(tmp_path, scenario)), "--lockstep",
               "--device", f"udpin:127.0.0.1:{vehicle_port}",
               "--gcs", f"udpin:127.0.0.1:{gcs_port}"],
        env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sitl = subprocess.Popen(
        CLI + ["sitl", "--scenario", scenario, "--ground-start", "--lockstep",
               "--connect", f"udpout:127.0.0.1:{vehicle_port}", "--json", str(out),
               "--log", str(log)],
        env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        gcs = subprocess.run(CLI + ["gcs", "--connect", f"udpout:127.0.0.1:{gcs_port}",
                                    "sleep 3", *steps],
                             env=ENV, capture_output=True, text=True, timeout=WALL_LIMIT_S)
        sitl_out, _ = sitl.communicate(timeout=60)
    finally:
        for p in (sitl, serve):
            if p.poll() is None:
                p.terminate()
        serve_out, _ = serve.communicate(timeout=30)
    assert gcs.returncode == 0, gcs.stdout + gcs.stderr + serve_out
    trajectory = [json.loads(line) for line in log.read_text().splitlines()
                  if line.startswith('{"t"')]
    return json.loads(out.read_text()), gcs.stdout, trajectory, serve_out


def _received(gcs_stdout):
    line = [ln for ln in gcs_stdout.splitlines() if "received" in ln][-1]
    return dict((k, int(n)) for k, n in re.findall(r"(\w+) (\d+)", line.split("received")[1]))


@pytest.mark.slow
def test_a_whole_sortie_commanded_by_a_ground_station(tmp_path):
    outcome, gcs, _, serve = _fly(tmp_path, [
        "arm", "takeoff", "wait hold 120", "mission", "wait mission 30", "wait hold 200",
        "land", "wait disarmed 120"])
    assert outcome["outcome"] == "landed", (outcome, gcs, serve)
    td = outcome["touchdown"]
    assert td["vertical_speed_m_s"] <= 0.5 and td["tilt_deg"] <= 5.0
    assert td["horizontal_speed_m_s"] <= 0.1
    # the mission part, in time from its start, against today's airborne start (in process)
    scenario = load_scenario("track-A")
    airborne = fly(scenario, make_controller("st-mpc", scenario)).rmse_to_reference_m
    assert outcome["rmse_to_reference_m"] <= 1.1 * airborne
    received = _received(gcs)
    assert received.get("COMMAND_ACK", 0) >= 4 and received.get("HEARTBEAT", 0) >= 2
    assert "HIL_ACTUATOR_CONTROLS" not in received      # never the actuator stream
    assert "ODOMETRY" not in received


@pytest.mark.slow
def test_an_offboard_square_by_setpoints_and_a_setpoint_outside_the_fence(tmp_path):
    fenced = tmp_path / "fenced.yaml"
    fenced.write_text(
        (REPO / "config" / "scenarios" / "track-A.yaml").read_text()
        + "envelope:\n  geofence: {x_range_m: [-1, 3], y_range_m: [-1, 3], "
          "z_range_m: [-1, 3]}\n")
    corners = [(1, 0, 1), (1, 1, 1), (0, 1, 1), (0, 0, 1)]
    steps = ["arm", "takeoff 1", "wait hold 120"]
    steps += [f"setpoint {x} {y} {z} 0 5" for x, y, z in corners]
    steps += ["setpoint 5 0 1 0 1", "wait hold 60",
              "waypoints 0.5 5 0 1", "sleep 1",                  # refused: leaves the fence
              "waypoints 0.5 1 1 1.5 0 0 1", "wait trajectory 30", "wait hold 120",
              "land", "wait disarmed 120"]
    outcome, gcs, traj, serve = _fly(tmp_path, steps, str(fenced))
    assert outcome["outcome"] == "landed", (outcome, gcs, serve)
    assert "setpoint refused: outside the geofence" in gcs
    assert "trajectory refused: point 0: outside the geofence" in gcs
    assert "flightctl phase trajectory: trajectory" in gcs
    x = np.array([s["x"][0:3] for s in traj])
    # every corner reached, in order, within 0.1 m (the plant's truth)
    k = 0
    for corner in corners:
        near = np.nonzero(np.linalg.norm(x[k:] - corner, axis=1) <= 0.1)[0]
        assert len(near), (corner, x[k:][-1])
        k += int(near[0])
    for point in [(1, 1, 1.5), (0, 0, 1)]:              # then the trajectory, in order
        near = np.nonzero(np.linalg.norm(x[k:] - point, axis=1) <= 0.1)[0]
        assert len(near), (point, x[k:][-1])
        k += int(near[0])
    # the refused setpoint moved nothing: the vehicle never left the fence (x <= 3)
    assert np.max(x[:, 0]) <= 1.2
    assert outcome["touchdown"]["vertical_speed_m_s"] <= 0.5
    received = _received(gcs)
    assert "HIL_ACTUATOR_CONTROLS" not in received and received.get("STATUSTEXT", 0) >= 5


@pytest.mark.slow
def test_sim_and_campaign_fly_sorties_from_the_ground(tmp_path):
    out = tmp_path / "sortie.json"
    sim = subprocess.run(CLI + ["sim", "--scenario", "track-A", "--controller", "mpc",
                                "--ground-start", "--json", str(out)],
                         env=ENV, capture_output=True, text=True, timeout=WALL_LIMIT_S)
    assert sim.returncode == 0, sim.stdout + sim.stderr
    record = json.loads(out.read_text())
    assert record["success"] and record["touchdown"]["landed"]
    z = np.array(record["x"])[:, 2]
    assert z[0] == 0.0 and z.max() >= 1.5                 # from the ground, up the track
    assert [p["to"] for p in record["phases"]] == ["idle", "takeoff", "hold", "mission",
                                                   "hold", "land", "disarmed"]
    camp = subprocess.run(CLI + ["campaign", "--scenario", "track-A", "--controllers", "mpc",
                                 "--grid", "1x1x1x2", "--workers", "1", "--ground-start",
                                 "--out", str(tmp_path / "camp")],
                          env=ENV, capture_output=True, text=True, timeout=WALL_LIMIT_S)
    assert camp.returncode == 0, camp.stdout + camp.stderr
    assert "| mpc | 3 | 3 (100 %) |" in (tmp_path / "camp" / "summary.md").read_text()


def test_gcs_script_errors_name_the_step(tmp_path):
    bad = subprocess.run(CLI + ["gcs", "arm", "takeoff x"], env=ENV, capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "takeoff x" in bad.stderr and "numbers" in bad.stderr
    bad = subprocess.run(CLI + ["gcs", "wait flying"], env=ENV, capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "PHASE one of disarmed, idle" in bad.stderr


def test_a_sortie_with_the_estimator_learns_in_the_air_only():
    """From the ground with a payload and a CoM offset: samples with the vehicle on the
    floor (the takeoff's start, the landing's end) hold the ground's force, which the
    model has not. Judged on the plant (the landing) and against the plant's true p; the
    code before this test flew this sortie to `solver_failed` after touchdown (24 QP
    failures, never disarmed)."""
    from sitl.sortie import fly_sortie
    sc = load_scenario("track-A")
    ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True})
    dp = np.array([0.03, -0.02, 0.01, 0.1])
    r = fly_sortie(sc, ctrl, dp=dp)
    assert r.success, r.failure_reason
    assert r.touchdown["landed"] and r.solver_failures == 0
    assert r.phases[-1]["to"] == "disarmed"
    p_true = np.array(sc.vehicle.nominal_params) + dp
    err = ctrl.estimator.p_hat - p_true
    assert abs(err[3]) <= 0.02 and np.all(np.abs(err[:2]) <= 0.005), err
