"""A real peer: MAVProxy (from PyPI) routes between `flightctl sitl` and `flightctl serve`
and its telemetry log holds the heartbeats of both sides."""

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hw_interface._mavlink import mavlink, mavutil

REPO = Path(__file__).resolve().parents[1]
MAVPROXY = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable)) or shutil.which(
    "mavproxy.py")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed (pip install MAVProxy, "
                    "in the dev extra)")
def test_mavproxy_sees_both_heartbeats(tmp_path):
    vehicle_port, service_port = free_port(), free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO), MAVLINK20="1")
    cli = [sys.executable, "-m", "flightctl.cli"]
    tlog = tmp_path / "mavproxy.tlog"
    procs = [subprocess.Popen(
        [sys.executable, MAVPROXY, f"--master=udpin:127.0.0.1:{vehicle_port}",
         f"--out=udpout:127.0.0.1:{service_port}", "--daemon", "--non-interactive",
         "--default-modules=", f"--logfile={tlog}", f"--state-basedir={tmp_path}"],
        env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen(
            cli + ["serve", "--config", str(REPO / "config" / "flightctl.yaml"), "--arm",
                   "--duration", "3", "--device", f"udpin:127.0.0.1:{service_port}"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
        sitl = subprocess.run(
            cli + ["sitl", "--scenario", "track-A", "--duration", "3",
                   "--command-timeout", "1.0",
                   "--connect", f"udpout:127.0.0.1:{vehicle_port}"],
            env=env, capture_output=True, text=True, timeout=90)
        assert "service heartbeat seen: True" in sitl.stdout, sitl.stdout + sitl.stderr
        procs[1].wait(timeout=30)
        time.sleep(0.5)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
    seen = set()
    log = mavutil.mavlink_connection(str(tlog))
    while (msg := log.recv_match(type="HEARTBEAT")) is not None:
        seen.add((msg.get_srcSystem(), msg.get_srcComponent(), msg.type))
    assert (1, 1, mavlink.MAV_TYPE_QUADROTOR) in seen, seen
    assert (1, 191, mavlink.MAV_TYPE_ONBOARD_CONTROLLER) in seen, seen
