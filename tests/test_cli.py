"""The command line every subcommand shares: help, version, logging flags, --json -, Ctrl-C."""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import flightctl
from flightctl.cli import build_parser, main

REPO = Path(__file__).resolve().parents[1]


def _ctrl_c_able():
    """A child whose SIGINT is at its default, as under a terminal. A shell starts background
    jobs (`cmd &`, CI wrappers) with SIGINT ignored, and Python keeps an ignored SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _subparsers(parser):
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action


def test_version_has_one_source():
    import tomllib

    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "version" in pyproject["project"]["dynamic"]
    assert pyproject["tool"]["setuptools"]["dynamic"]["version"]["attr"] \
        == "flightctl._version.__version__"
    out = subprocess.run([sys.executable, "-m", "flightctl.cli", "--version"],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert out.returncode == 0
    assert out.stdout.strip() == f"flightctl {flightctl.__version__}"


def test_every_option_of_every_subcommand_has_help():
    parser = build_parser()
    sub = _subparsers(parser)
    missing = []
    for name, p in sub.choices.items():
        for action in p._actions:
            if action.help in (None, "", argparse.SUPPRESS) and action.option_strings:
                missing.append(f"{name} {'/'.join(action.option_strings)}")
            if not action.option_strings and action.dest != "help" and not action.help:
                missing.append(f"{name} <{action.dest}>")
    assert not missing, missing


def test_top_level_help_lists_every_subcommand_with_a_line():
    parser = build_parser()
    sub = _subparsers(parser)
    text = parser.format_help()
    helped = {a.dest: a.help for a in sub._choices_actions}
    assert set(helped) == set(sub.choices)
    for name, line in helped.items():
        assert line, name
        assert len(line) <= 54, (name, "help wraps in an 80-column `flightctl --help`")
        assert name in text


@pytest.mark.parametrize("argv, level", [
    (["sim", "--scenario", "track-A"], None),
    (["sim", "--scenario", "track-A", "-v"], "INFO"),
    (["-v", "sim", "--scenario", "track-A"], "INFO"),
    (["sim", "--scenario", "track-A", "-q"], "ERROR"),
    (["-v", "sim", "--scenario", "track-A", "--log-level", "debug"], "DEBUG"),
    (["replay", "x.jsonl", "--rerun", "save", "x.rrd", "-q"], "ERROR"),
])
def test_logging_flags_before_or_after_any_subcommand(argv, level):
    assert build_parser().parse_args(argv).log_level == level


def test_every_subcommand_takes_the_logging_flags():
    parser = build_parser()
    for name, p in _subparsers(parser).choices.items():
        flags = {s for a in p._actions for s in a.option_strings}
        assert {"-v", "-q", "--log-level"} <= flags, name


SHORT_TRACK = """\
kind: tracking
vehicle: iris_sim
controller: tracking_sim
start: [0.0, 0.0, 1.0]
waypoints: [[0, 0, 1], [1, 0, 1]]
speed_m_s: 0.5
yaw: constant
duration_s: 1.0
"""


def test_json_dash_writes_the_record_to_stdout(capsys, tmp_path, monkeypatch):
    (tmp_path / "short.yaml").write_text(SHORT_TRACK)
    monkeypatch.chdir(tmp_path)
    rc = main(["sim", "--scenario", "short.yaml", "--controller", "mpc", "--json", "-"])
    out, err = capsys.readouterr()
    record = json.loads(out)                       # stdout is the JSON and nothing else
    assert rc == 0 and record["success"] is True
    assert "success: True" in err                  # the human summary moved to stderr
    assert not Path("-").exists()
    prov = record["provenance"]
    assert prov["flightctl"]["version"] == flightctl.__version__
    assert prov["settings"]["controller_kind"] == "mpc"
    assert prov["settings"]["scenario"]["controller"]["horizon"] > 0


def test_ctrl_c_ends_a_command_with_one_line_and_130(tmp_path):
    # A long command (a 60 s timer probe) is interrupted once it has started its work.
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "flightctl.cli", "bench", "-v",
                             "--timer-probe", "50", "--probe-s", "60"], cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, preexec_fn=_ctrl_c_able)
    try:
        deadline = time.monotonic() + 120
        line = ""
        while time.monotonic() < deadline and "timer probe" not in line:
            line = proc.stderr.readline()
            assert line or proc.poll() is None, "bench ended before it was interrupted"
        os.killpg(proc.pid, signal.SIGINT)        # what a terminal's Ctrl-C does
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert err.strip().splitlines() == ["flightctl bench: interrupted"], err


@pytest.mark.slow
def test_ctrl_c_on_a_campaign_one_line_no_worker_tracebacks(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = tmp_path / "camp"
    proc = subprocess.Popen([sys.executable, "-m", "flightctl.cli", "campaign", "--scenario",
                             "aperture", "--controllers", "mpc", "--grid", "3x3x1x3",
                             "--workers", "1", "--out", str(out), "--progress-interval", "0"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_ctrl_c_able)
    try:
        deadline = time.monotonic() + 300
        runs = out / "runs.csv"
        while time.monotonic() < deadline and proc.poll() is None:
            if runs.exists() and runs.read_text().count("\n") >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the campaign ended before it was interrupted"
        os.killpg(proc.pid, signal.SIGINT)        # the CLI and its pool worker, as Ctrl-C
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    lines = [ln for ln in err.splitlines() if not ln.startswith("campaign: ")]  # progress
    assert lines == ["flightctl campaign: interrupted; finished runs are kept, re-run the "
                     "command to resume"], err


@pytest.mark.slow
def test_ctrl_c_on_serve_and_sitl_stops_them_cleanly_with_130(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    sitl_log = tmp_path / "sitl.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "flightctl.cli", "sitl", "--scenario",
                             "track-A", "--with-serve", "--duration", "60", "--connect",
                             f"udpout:127.0.0.1:{port}", "--log", str(sitl_log)],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            preexec_fn=_ctrl_c_able)
    try:
        deadline = time.monotonic() + 300    # a first run compiles the model and the plant
        while time.monotonic() < deadline and proc.poll() is None:
            if sitl_log.exists() and sitl_log.read_text().count("\n") >= 20:
                break                        # flying: both have their handlers installed
            time.sleep(0.1)
        assert proc.poll() is None, "sitl ended before it was interrupted"
        os.killpg(proc.pid, signal.SIGINT)        # Ctrl-C reaches sitl and its serve
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, out
    assert "flightctl serve: stopped" in out and "flightctl sitl: flew" in out
    assert "Traceback" not in out


def test_bench_json_dash_carries_provenance(capsys):
    assert main(["bench", "--timer-probe", "200", "--probe-s", "0.2", "--json", "-"]) == 0
    out, err = capsys.readouterr()
    record = json.loads(out)
    assert set(record["timer_probe"]) == {"sleep", "spin"}
    assert record["provenance"]["settings"] == {"probe_s": 0.2}
    assert record["provenance"]["dependencies"]["numpy"]
    assert "loop at 200 Hz" in err
