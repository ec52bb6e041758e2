"""Bad input to a flying service (real time, loopback UDP): every kind is rejected and
counted, no command is non-finite, and the loop keeps its rate. With signing on, unsigned
and badly signed packets are dropped and counted while the signed plant flies."""

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from flightctl.model import hover_state
from hw_interface._mavlink import mavlink
from hw_interface.odometry import encode_odometry

REPO = Path(__file__).resolve().parents[1]
FLIGHT_S = 3.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def odometry_bytes(system_id=1, time_s=1e3, mutate=None, sign_key=None,
                   component_id=1) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    if sign_key is not None:
        mav.signing.secret_key = sign_key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = 10**12
    msg = encode_odometry(mav, time_s, hover_state([0.0, 0.0, 1.0]))
    if mutate:
        mutate(msg)
    return bytes(msg.pack(mav))


def wait_armed(log: Path, timeout_s=120.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if log.exists() and '"armed": true' in log.read_text():
            return
        time.sleep(0.05)
    raise AssertionError("service never armed")


def fly_with_injection(tmp_path, inject, serve_config=None, sitl_extra=()):
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cli = [sys.executable, "-m", "flightctl.cli"]
    serve_log = tmp_path / "serve.jsonl"
    serve = subprocess.Popen(
        cli + ["serve", "--config", str(serve_config or REPO / "config" / "flightctl.yaml"),
               "--arm", "--duration", str(FLIGHT_S), "--device", f"udpin:127.0.0.1:{port}",
               "--log", str(serve_log)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sitl = subprocess.Popen(
        # --command-timeout 1: the vehicle's 0.1 s command-loss failsafe is tested elsewhere
        cli + ["sitl", "--scenario", "track-A", "--duration", str(FLIGHT_S),
               "--command-timeout", "1.0", "--connect", f"udpout:127.0.0.1:{port}",
               *sitl_extra],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_armed(serve_log)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            inject(lambda data: sock.sendto(data, ("127.0.0.1", port)))
        sitl_out, _ = sitl.communicate(timeout=60)
        serve_out, _ = serve.communicate(timeout=60)
    finally:
        for p in (sitl, serve):
            if p.poll() is None:
                p.kill()
    lines = [json.loads(line) for line in serve_log.read_text().splitlines()]
    cycles = [r for r in lines if "k" in r]
    return serve.returncode, serve_out, sitl_out, cycles, lines[-1]


def assert_loop_kept_rate(cycles):
    armed = [c for c in cycles if c["armed"]]
    assert len(armed) >= 0.9 * FLIGHT_S * 50, len(armed)
    intervals = np.diff([c["tick_s"] for c in armed])
    assert abs(np.median(intervals) - 0.02) < 1e-3
    for c in cycles:
        assert all(math.isfinite(w) and 0 <= w <= 1100.0 for w in c["command_rad_s"]), c


def test_bad_input_rejected_counted_and_loop_keeps_rate(tmp_path):
    def nan(m):
        m.x = float("nan")

    def bad_quat(m):
        m.q = [2.0, 0.0, 0.0, 0.0]

    def wrong_frame(m):
        m.frame_id = mavlink.MAV_FRAME_BODY_FRD

    # Each bad ODOMETRY from a component of the vehicle's system of its own: the service
    # decodes only the newest ODOMETRY per sender and cycle, and on a loaded machine
    # (cycles late, several injections in one read) one injection must not supersede
    # another undecoded.
    good = odometry_bytes()
    rounds = 3
    mutations = [dict(mutate=nan), dict(mutate=bad_quat), dict(mutate=wrong_frame),
                 dict(time_s=1e-6)]                                       # time backwards
    kinds = [[odometry_bytes(component_id=2 + r * len(mutations) + i, **m)
              for i, m in enumerate(mutations)] + [
        odometry_bytes(system_id=7, component_id=1 + r),                  # wrong system
        bytes(range(0, 200)),                                             # random bytes
        good[: len(good) // 2],                                           # truncated
        good * 40,                                                        # oversized
    ] for r in range(rounds)]

    def inject(send):
        for round_kinds in kinds:
            for data in round_kinds:
                send(data)
                time.sleep(0.03)
            time.sleep(0.1)

    rc, out, sitl_out, cycles, last = fly_with_injection(tmp_path, inject)
    assert rc == 0, out
    extra = last["extra"]
    for reason in ("non_finite", "bad_quaternion", "wrong_frame", "time_backwards",
                   "wrong_system"):
        assert extra["odometry rejected"].get(reason, 0) >= 3, (reason, extra)
    for reason in ("bad_prefix", "truncated", "oversized_datagram"):
        assert extra["link dropped"].get(reason, 0) >= 3, (reason, extra)
    assert_loop_kept_rate(cycles)
    assert "event: None" in sitl_out, sitl_out


def test_signing_drops_unsigned_and_badly_signed(tmp_path):
    key = tmp_path / "key"
    key.write_bytes(bytes(range(32)))
    key.chmod(0o600)
    cfg = yaml.safe_load((REPO / "config" / "flightctl.yaml").read_text())
    cfg["signing"] = {"enabled": True, "key_path": str(key),
                      "timestamp_path": str(tmp_path / "serve.ts"), "link_id": 0}
    cfg_path = tmp_path / "flightctl.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))

    def inject(send):
        for _ in range(5):
            send(odometry_bytes(time_s=1e4))                               # unsigned
            send(odometry_bytes(time_s=1e4, sign_key=bytes(32)))           # wrong key
            time.sleep(0.1)

    rc, out, sitl_out, cycles, last = fly_with_injection(
        tmp_path, inject, cfg_path,
        ("--signing-key", str(key), "--signing-timestamp", str(tmp_path / "sitl.ts")))
    assert rc == 0, out
    dropped = last["extra"]["link dropped"]
    assert dropped.get("unsigned", 0) >= 5 and dropped.get("bad_signature", 0) >= 5, dropped
    # every signed estimate passed the link (the service decodes only the newest per cycle)
    extra = last["extra"]
    assert extra["odometry accepted"] + extra["odometry superseded"] > FLIGHT_S * 150
    assert all(c["estimate"] == "valid" for c in cycles if c["armed"])
    assert_loop_kept_rate(cycles)
