"""systemd unit files: `systemd-analyze verify` passes and the service unit keeps the
properties the issue asks for (notify, watchdog, restart, real time allowed)."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
UNITS = ("flightctl.service", "flightctl-sitl.service")
INSTALL_PREFIX = "/opt/flightctl"


def _settings(path: Path) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith(("#", "[")) and "=" in line:
            key, value = line.split("=", 1)
            out.setdefault(key, []).append(value)
    return out


def test_service_unit_properties():
    s = _settings(REPO / "systemd" / "flightctl.service")
    assert s["Type"] == ["notify"]
    assert s["Restart"] == ["on-failure"]
    assert "WatchdogSec" in s and "LimitRTPRIO" in s and s["LimitMEMLOCK"] == ["infinity"]
    assert s.get("RestrictRealtime", ["no"]) != ["yes"]
    assert "flightctl_experiment.yaml" in s["ExecStart"][0]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None,
                    reason="systemd-analyze not installed (apt-get install systemd)")
def test_units_verify(tmp_path):
    # Install the units as they would be on the NUC: /opt/flightctl -> a prefix whose
    # .venv/bin/flightctl exists, so verify can check the ExecStart= executable.
    prefix = tmp_path / "opt" / "flightctl"
    (prefix / ".venv" / "bin").mkdir(parents=True)
    exe = prefix / ".venv" / "bin" / "flightctl"
    exe.write_text("#!/bin/sh\nexit 0\n")
    exe.chmod(0o755)
    units = []
    for name in UNITS:
        text = (REPO / "systemd" / name).read_text().replace(INSTALL_PREFIX, str(prefix))
        unit = tmp_path / name
        unit.write_text(text)
        units.append(str(unit))
    env = dict(os.environ, SYSTEMD_LOG_LEVEL="warning")
    proc = subprocess.run(["systemd-analyze", "verify", *units], capture_output=True,
                          text=True, env=env, timeout=60)
    problems = [line for line in (proc.stdout + proc.stderr).splitlines()
                if any(name in line for name in UNITS)]
    assert proc.returncode == 0 and not problems, proc.stdout + proc.stderr
