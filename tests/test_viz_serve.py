"""`flightctl sitl --with-serve --rerun save`: the service's recording, read back."""

import os
import socket
import subprocess
import sys
from pathlib import Path

from rerun.chunk import RrdReader

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_served_flight_records_the_tubes_from_any_folder(tmp_path):
    rrd = tmp_path / "serve.rrd"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    # run from tmp_path: the default service config must resolve against the project
    done = subprocess.run(
        [sys.executable, "-m", "flightctl.cli", "sitl", "--scenario", "track-A", "--lockstep",
         "--with-serve", "--duration", "1.0", "--connect", f"udpout:127.0.0.1:{_free_port()}",
         "--rerun", "save", str(rrd)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    rows: dict[str, int] = {}
    for chunk in RrdReader(str(rrd)).stream():
        path = str(chunk.entity_path)
        rows[path] = rows.get(path, 0) + chunk.num_rows
    for path in ("/world/drone", "/world/prediction", "/world/tube", "/plots/rotor0",
                 "/plots/tube_radius", "/plots/cycle_ms"):
        assert path in rows, sorted(rows)
    # one prediction per controller cycle: 1.0 s at 50 Hz
    assert 45 <= rows["/world/prediction"] <= 52, rows["/world/prediction"]
