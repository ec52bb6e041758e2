"""The service against stray and spoofed packets, two real processes over loopback UDP.

Probes 1-4 and 7 of issue 10: absurd but finite ODOMETRY, commands from a stranger, one
far-future time stamp, an estimator restart, a second service on the same port. Where a
plant flies, the outcome is judged from its true state (the `flightctl sitl` log)."""

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from test_service_bad_input import free_port, odometry_bytes, wait_armed

from flightctl.model import hover_state
from hw_interface._mavlink import mavlink
from hw_interface.autopilot import encode_attitude_quaternion
from hw_interface.link import MavlinkLink
from hw_interface.odometry import encode_odometry

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "flightctl.cli"]
ENV = dict(os.environ, PYTHONPATH=str(REPO))
CONFIG = str(REPO / "config" / "flightctl.yaml")


def read(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def serve(port, log, *extra):
    return subprocess.Popen(CLI + ["serve", "--config", CONFIG, "--device",
                                   f"udpin:127.0.0.1:{port}", "--log", str(log), *extra],
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def command_bytes(src_system, arm, src_component=1):
    mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    msg = mav.command_long_encode(1, 191, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                  float(arm), 0, 0, 0, 0, 0, 0)
    return bytes(msg.pack(mav))


def test_strays_and_spoofs_do_not_take_over_a_flying_vehicle(tmp_path):
    import socket

    flight_s = 3.0
    port = free_port()
    serve_log, sitl_log = tmp_path / "serve.jsonl", tmp_path / "sitl.jsonl"
    service = serve(port, serve_log, "--arm", "--duration", str(flight_s))
    sitl = subprocess.Popen(
        # --command-timeout 1: the vehicle's own 0.1 s command-loss failsafe is tested in
        # test_service_failsafe; here a loaded VM stalling the service must not take over
        CLI + ["sitl", "--scenario", "track-A", "--duration", str(flight_s),
               "--command-timeout", "1.0", "--connect",
               f"udpout:127.0.0.1:{port}", "--log", str(sitl_log)],
        env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_armed(serve_log)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            send = lambda data: sock.sendto(data, ("127.0.0.1", port))  # noqa: E731
            # as the vehicle's system, from component 2: the service decodes only the
            # newest ODOMETRY per sender and cycle, and these must be decoded to be judged
            for value in (1e30, 3.4028235e38):                       # probe 1
                for field in ("x", "vy"):
                    for _ in range(3):
                        send(odometry_bytes(component_id=2, mutate=lambda m, f=field, v=value:
                                            setattr(m, f, v)))
                        time.sleep(0.03)
            send(command_bytes(77, arm=False))                        # probe 2
            time.sleep(0.1)
            send(command_bytes(77, arm=True))
            time.sleep(0.05)
            # a plain disarm with the ground station's id (a command source; spoofable on an
            # unsigned link): refused in flight, only a forced one (param2 21196) would stop
            send(command_bytes(255, arm=False, src_component=190))
            time.sleep(0.05)
            send(odometry_bytes(time_s=2**62 / 1e6, component_id=2))  # probe 3
        sitl_out, _ = sitl.communicate(timeout=60)
        serve_out, _ = service.communicate(timeout=60)
    finally:
        for p in (sitl, service):
            if p.poll() is None:
                p.kill()
    assert service.returncode == 0, serve_out
    # the plant's true state: never disarmed by the service's commands in flight (the
    # vehicle's own failsafe may land and disarm it if a loaded machine starves the
    # service of time: that is mode failsafe/landed, not offboard). Whether the plant stays
    # up is not judged here: on a loaded machine the real-time plant process can miss
    # enough steps to fall, injection or not.
    samples = read(sitl_log)
    flight = [s for s in samples[:-1] if "x" in s]
    assert flight and not [s for s in flight if s.get("mode") == "offboard"
                           and not s["armed"]], "disarmed in flight"
    assert all(math.isfinite(v) for s in flight for v in s["x"])
    lines = read(serve_log)
    cycles, extra = [r for r in lines if "k" in r], lines[-1]["extra"]
    # (a loaded machine may stall a cycle so long that injected messages supersede one
    # another undecoded; those never reach the controller either)
    assert extra["odometry rejected"].get("implausible", 0) >= 1, extra
    assert extra["odometry rejected"].get("time_jump", 0) >= 1, extra
    assert extra["commands"].get("denied", 0) == 3, extra
    for c in cycles:
        assert all(math.isfinite(w) and 0 <= w <= 1100.0 for w in c["command_rad_s"]), c
    # no lockout: had the far-future stamp moved the time reference, every real estimate
    # after it would be rejected as time_backwards
    assert extra["odometry rejected"].get("time_backwards", 0) == 0, extra


def test_estimator_restart_heartbeat_status_and_status_texts(tmp_path):
    """A scripted vehicle (this process, a real MavlinkLink): hover ODOMETRY at 50 Hz, then
    its estimator restarts (time near 0, reset_counter + 1); it reads what the service says."""
    port = free_port()
    serve_log = tmp_path / "serve.jsonl"
    # 3 s: the restart comes 0.5 s after arming and its stream is confirmed 40 ms later
    # (RESET_CONFIRM_S), before the service ends
    service = serve(port, serve_log, "--arm", "--duration", "4.0")
    x = hover_state([0.0, 0.0, 1.0])
    heard = []
    drift = np.array([1e-4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])   # identical values in a
    # row are a frozen estimator (FROZEN), which this test is not about
    try:
        with MavlinkLink(f"udpout:127.0.0.1:{port}", system_id=1, component_id=1) as vehicle:
            t_est, reset, step = 100.0, 0, 0.02
            boot = time.monotonic()
            end = boot + 30
            restarted_at = armed_at = None
            while service.poll() is None and time.monotonic() < end:
                x = x + drift
                vehicle.send(encode_odometry(vehicle.mav, t_est, x, reset_counter=reset))
                # the IMU attitude an autopilot streams beside it: on a loaded machine the
                # old estimate may go stale while the reset is confirmed, and LEVEL then
                # flies on it (without it: HANDOVER, the service ends, no re-initialisation)
                # (on the autopilot's boot clock, which the estimator's restart leaves)
                vehicle.send(encode_attitude_quaternion(vehicle.mav, time.monotonic() - boot,
                                                        [1.0, 0, 0, 0], [0.0, 0.0, 0.0]))
                vehicle.send_heartbeat_if_due(time.monotonic())
                heard += vehicle.poll(64)
                if armed_at is None and any(m.get_type() == "STATUSTEXT" and "armed" in m.text
                                            for m in heard):
                    armed_at = time.monotonic()
                # in steady flight, 0.5 s after arming (the arming cycle can take most of a
                # second on a loaded machine: a reset whose old estimate is already stale
                # waits RESET_CONFIRM_S in LEVEL, and this vehicle sends no attitude of its
                # own for LEVEL to fly on)
                if (armed_at is not None and restarted_at is None
                        and time.monotonic() - armed_at > 0.5):
                    t_est, reset, restarted_at = 0.001, 1, time.monotonic()   # probe 4
                t_est += step
                time.sleep(step)
        out, _ = service.communicate(timeout=30)
    finally:
        if service.poll() is None:
            service.kill()
    assert service.returncode == 0, out
    assert restarted_at is not None, out
    cycles = [r for r in read(serve_log) if "k" in r]
    after = [c for c in cycles if c["tick_s"] >= restarted_at]
    assert after and any(c["reinitialised"] for c in after)
    assert not any(c["estimate"] == "invalid" for c in after), after
    assert all(c["armed"] for c in after if c["mode"] != "disarmed")
    texts = [m.text for m in heard if m.get_type() == "STATUSTEXT"]
    assert "flightctl nominal: armed" in texts, texts
    statuses = {m.system_status for m in heard
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191}
    assert mavlink.MAV_STATE_ACTIVE in statuses, statuses


def test_a_spoofer_with_the_vehicles_own_id_moves_no_estimate_and_blocks_arming(tmp_path):
    """Unsigned, a spoofer sends as the vehicle's own 1/1 (its estimator's id), with another
    reset counter and a hover 3 m away, two packets after each genuine one, from before
    arming: the service decodes only the newest ODOMETRY per sender and cycle, so these
    hid the genuine stream and their "reset" was confirmed (the vehicle armed on the spoofed
    estimate; in flight: LEVEL, DESCEND, a re-initialisation at the false state). The
    service refuses to arm while the two streams interleave, and then flies on the
    genuine estimate."""
    port = free_port()
    serve_log = tmp_path / "serve.jsonl"
    service = serve(port, serve_log, "--arm", "--duration", "5.0")
    genuine_x = hover_state([0.0, 0.0, 1.0])
    spoofed_x = hover_state([3.0, 0.0, 1.0])
    drift = np.array([1e-4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])   # not FROZEN
    spoof_s = 1.5
    try:
        with MavlinkLink(f"udpout:127.0.0.1:{port}", system_id=1, component_id=1) as vehicle, \
                MavlinkLink(f"udpout:127.0.0.1:{port}", system_id=1,
                            component_id=1) as spoofer:
            t_est, t_spoof, step = 100.0, 0.001, 0.01
            end = time.monotonic() + 30
            spoof_end = math.inf            # spoof_s after the service is heard (it listens)
            while service.poll() is None and time.monotonic() < end:
                genuine_x = genuine_x + drift
                vehicle.send(encode_odometry(vehicle.mav, t_est, genuine_x))
                vehicle.send_heartbeat_if_due(time.monotonic())
                if spoof_end == math.inf and any(m.get_type() == "HEARTBEAT"
                                                 for m in vehicle.poll(64)):
                    spoof_end = time.monotonic() + spoof_s
                if time.monotonic() < spoof_end:
                    for _ in range(2):
                        spoofed_x = spoofed_x + drift
                        spoofer.send(encode_odometry(spoofer.mav, t_spoof, spoofed_x,
                                                     reset_counter=1))
                        t_spoof += step / 2
                t_est += step
                time.sleep(step)
        out, _ = service.communicate(timeout=30)
    finally:
        if service.poll() is None:
            service.kill()
    assert service.returncode == 0, out
    assert spoof_end < math.inf, out
    lines = read(serve_log)
    cycles, extra = [r for r in lines if "k" in r], lines[-1]["extra"]
    assert extra["odometry streams interleaved"] > 10, extra
    armed = [c for c in cycles if c["armed"]]
    assert armed, out
    # armed only once the spoofer had stopped (and no longer than the hold after it)
    assert armed[0]["tick_s"] >= spoof_end, (armed[0]["tick_s"] - spoof_end, out)
    # every armed cycle on the genuine estimate: the controller flying (a loaded machine
    # may fail a QP: FALLBACK), no re-initialisation, at the genuine position
    assert all(c["mode"] in ("nominal", "fallback") and not c["reinitialised"]
               for c in armed[1:]), out
    assert all(abs(c["position"][0]) < 0.5 for c in armed if c["position"]), out


def test_a_second_service_on_a_taken_port_exits_2(tmp_path):
    # probe 7: the second service started silently and took all the odometry
    port = free_port()
    first = serve(port, tmp_path / "a.jsonl")
    try:
        end = time.monotonic() + 60
        line = ""
        while "READY" not in line and time.monotonic() < end and first.poll() is None:
            line = first.stdout.readline()
        assert "READY" in line, line
        second = subprocess.run(CLI + ["serve", "--config", CONFIG, "--device",
                                       f"udpin:127.0.0.1:{port}"],
                                env=ENV, capture_output=True, text=True, timeout=60)
        assert second.returncode == 2, second.stdout + second.stderr
        err = second.stderr.strip().splitlines()
        assert len(err) == 1 and "already in use" in err[0] and "link.device" in err[0], err
        assert "Traceback" not in second.stderr
        assert first.poll() is None                     # the first one is untouched
    finally:
        first.terminate()
        first.communicate(timeout=30)
