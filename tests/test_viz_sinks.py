"""rerun sinks as a user meets them: spawn, connect with and without a viewer, serve-web
bound to loopback, provenance in the recording, and replay of a served flight."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from flightctl import load_scenario  # noqa: E402
from flightctl.cli import main  # noqa: E402
from flightctl.viz.logger import (  # noqa: E402
    TubeLogger,
    open_recording,
    parse_sinks,
    start_web_viewer,
    viewer_answers,
)

REPO = Path(__file__).resolve().parents[1]


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rows(path) -> dict[str, list]:
    out: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream():
        out.setdefault(str(chunk.entity_path), []).append(chunk)
    return out


def _column(chunks, name: str) -> list:
    values = []
    for chunk in chunks:
        batch = chunk.to_record_batch()
        if name in batch.schema.names:
            values += batch.column(name).to_pylist()
    return values


@pytest.mark.slow
def test_spawn_hands_rerun_the_recording_it_streams():
    calls = []

    def fake_spawn(**kwargs):
        # rerun.spawn ignores the call ("Rerun is disabled") unless this recording is on
        assert rr.is_enabled(kwargs["recording"])
        calls.append(kwargs)

    assert not rr.is_enabled()          # no global recording: the old call was a no-op
    opened = open_recording(parse_sinks([["spawn"]]), spawner=fake_spawn)
    try:
        assert len(calls) == 1 and calls[0]["recording"] is opened.stream
        assert calls[0]["connect"] is False and opened.live_sinks == 1
    finally:
        opened.stream.disconnect()


def test_connect_without_a_viewer_logs_nothing_and_says_so(tmp_path):
    url = f"rerun+http://127.0.0.1:{_free_tcp_port()}/proxy"
    assert not viewer_answers(url)
    logger = TubeLogger(load_scenario("aperture"), [["connect", url]])
    try:
        assert logger.live_sinks == 0
        assert logger.log_cycle(0.0, np.zeros(13), np.zeros(4), None) is False
    finally:
        logger.close()
    assert logger.logged == 0 and logger.enqueued == 0
    assert logger.outcome().startswith("nothing logged: no viewer answers at " + url)


def test_connect_to_a_listening_viewer_is_kept():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        assert viewer_answers(f"rerun+http://127.0.0.1:{server.getsockname()[1]}/proxy")


def _listeners(port: int) -> set[str]:
    """Local addresses listening on TCP `port` (from /proc/net/tcp)."""
    out = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        ip_hex, port_hex = local.split(":")
        if state == "0A" and int(port_hex, 16) == port:
            out.add(socket.inet_ntoa(bytes.fromhex(ip_hex)[::-1]))
    return out


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs /proc/net/tcp")
def test_serve_web_binds_loopback_only_unless_told():
    web, grpc = _free_tcp_port(), _free_tcp_port()
    proc = start_web_viewer(web, "127.0.0.1", grpc)
    try:
        assert _listeners(web) == {"127.0.0.1"} and _listeners(grpc) == {"127.0.0.1"}
        import urllib.request
        page = urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10).read()
        assert b"<html" in page.lower()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    # Ending the process we started ends the server: nothing keeps its ports.
    assert _listeners(web) == set() and _listeners(grpc) == set()
    assert parse_sinks([["serve-web"]]) == [("serve-web", (9090, "127.0.0.1"))]
    assert parse_sinks([["serve-web", "8080", "0.0.0.0"]]) == [("serve-web",
                                                                 (8080, "0.0.0.0"))]
    with pytest.raises(ValueError, match="PORT"):
        parse_sinks([["serve-web", "http"]])


def test_recording_carries_provenance(tmp_path):
    out = tmp_path / "p.rrd"
    assert main(["sim", "--scenario", "aperture", "--controller", "mpc", "--rerun", "save",
                 str(out)]) in (0, 1)
    text = _column(_rows(out)["/provenance"], "TextDocument:text")[0][0]
    prov = json.loads(text.split("\n", 2)[2])
    assert prov["dependencies"]["rerun-sdk"] == rr.__version__
    assert prov["settings"]["controller_kind"] == "mpc"
    assert prov["settings"]["scenario"]["name"] == "aperture"


def test_replay_missing_file_is_one_line_exit_2(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none.jsonl"), "--rerun", "save",
                 str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.jsonl: no such file" in err[0]


@pytest.mark.slow
def test_replay_of_a_served_flight_draws_what_the_live_viewer_drew(tmp_path):
    cfg = yaml.safe_load((REPO / "config" / "flightctl.yaml").read_text())
    cfg.update(log_prediction=True, scenario="track-A")
    cfg_path = tmp_path / "serve.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    live, replayed, log = tmp_path / "live.rrd", tmp_path / "replay.rrd", tmp_path / "c.jsonl"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    done = subprocess.run(
        [sys.executable, "-m", "flightctl.cli", "sitl", "--scenario", "track-A", "--lockstep",
         "--with-serve", "--duration", "1.0", "--serve-config", str(cfg_path),
         "--serve-log", str(log), "--connect", f"udpout:127.0.0.1:{_free_udp_port()}",
         "--rerun", "save", str(live)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
    assert done.returncode in (0, 1), done.stdout + done.stderr
    first = json.loads(log.read_text().splitlines()[0])
    assert first["provenance"]["settings"]["service"]["log_prediction"] is True
    assert main(["replay", str(log), "--config", str(cfg_path), "--rerun", "save",
                 str(replayed)]) == 0
    a, b = _rows(live), _rows(replayed)
    for path in ("/world/prediction", "/world/tube", "/world/drone", "/plots/rotor0",
                 "/plots/tube_radius"):
        assert path in b, (path, sorted(b))
    missing = {p for p in a if not p.startswith("/plots/dropped")} - set(b)
    assert not missing, missing            # every live entity is in the replay
    for path, column in (("/world/prediction", "LineStrips3D:strips"),
                         ("/world/tube", "Ellipsoids3D:half_sizes")):
        live_v, replay_v = _column(a[path], column), _column(b[path], column)
        assert len(live_v) == len(replay_v) > 10   # every flown cycle, however many
        np.testing.assert_allclose(np.array(live_v[-1], dtype=float),
                                   np.array(replay_v[-1], dtype=float), rtol=1e-5,
                                   atol=1e-7)
