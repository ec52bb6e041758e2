"""Probe 9 of issue 10: malformed input to sim/serve/campaign/sitl/bench. Every one ends
with exit 2 and one line naming the file or option and what was expected, before anything
flies; no traceback. Then the cases that need processes: `sitl --with-serve` when the
service dies, two campaigns into one folder, a killed campaign's workers."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_campaign import SHORT_APERTURE
from test_service_bad_input import free_port

from flightctl.campaign.command import lock_folder
from flightctl.cli import main

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "flightctl.cli"]
ENV = dict(os.environ, PYTHONPATH=str(REPO))


@pytest.fixture(scope="module")
def bad(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "binary.yaml").write_bytes(bytes(range(256)))
    (d / "folder").mkdir()
    (d / "a-file").write_text("x")
    (d / "key-0644").write_bytes(bytes(32))
    (d / "key-0644").chmod(0o644)
    (d / "key").write_bytes(bytes(32))
    (d / "key").chmod(0o600)
    (d / "corrupt.ts").write_text("garbage")
    (d / "too-fast.yaml").write_text("scenario: track-A\nestimate: {speed_max_m_s: 300}\n")
    for name, signing in (("sign-0644.yaml", f"key_path: {d}/key-0644"),
                          ("sign-missing.yaml", f"key_path: {d}/no-key"),
                          ("sign-corrupt.yaml", f"key_path: {d}/key")):
        ts = d / "corrupt.ts" if "corrupt" in name else d / "fresh.ts"
        (d / name).write_text(f"scenario: track-A\nsigning: {{enabled: true, {signing}, "
                              f"timestamp_path: {ts}}}\n")
    return d


# (argv, words the one line must contain)
CASES = [
    (["serve", "--config", "{d}/binary.yaml"], ["binary.yaml", "not a text file"]),
    (["serve", "--config", "{d}/folder"], ["folder", "is a directory"]),
    (["serve", "--config", "{d}/nope.yaml"], ["nope.yaml", "not found"]),
    (["serve", "--config", "{d}/sign-0644.yaml"], ["signing.key_path", "0644"]),
    (["serve", "--config", "{d}/too-fast.yaml"],
     ["estimate.speed_max_m_s", "at most the vehicle's physical limit"]),
    (["serve", "--config", "{d}/sign-missing.yaml"], ["signing.key_path", "no-key"]),
    (["serve", "--config", "{d}/sign-corrupt.yaml"], ["signing.timestamp_path", "corrupt"]),
    (["serve", "--log", "{d}/no-folder/x.jsonl"], ["log_path", "does not exist"]),
    (["serve", "--log", "{d}/folder"], ["log_path", "is a directory"]),
    (["serve", "--tlog", "{d}/no-folder/x.tlog"], ["link.tlog_path", "does not exist"]),
    (["serve", "--device", "tcp:127.0.0.1:5760"], ["link.device", "udpin:HOST:PORT"]),
    (["serve", "--device", "bogus"], ["link.device", "udpin:HOST:PORT"]),
    (["serve", "--device", "udpin:127.0.0.1:99999"], ["link.device", "0..65535"]),
    (["serve", "--horizon", "0"], ["horizon", "[2, 200]"]),
    (["serve", "--rate", "0"], ["rate_hz", "[1.0, 1000.0]"]),
    (["serve", "--duration", "0"], ["--duration", "(0.0, inf]"]),
    (["sim", "--scenario", "track-A", "--dp", "0", "0", "0", "-5"], ["--dp", "payload mass"]),
    (["sim", "--scenario", "track-A", "--dp", "nan", "0", "0", "0"], ["--dp", "finite"]),
    (["sim", "--scenario", "track-A", "--dp", "0", "3", "0", "0"], ["--dp", "CoM offset"]),
    (["sim", "--scenario", "track-A", "--horizon", "0"], ["--horizon", "[2, 200]"]),
    (["sim", "--scenario", "track-A", "--json", "{d}/folder"], ["--json", "is a directory"]),
    (["sim", "--scenario", "track-A", "--json", "{d}/no-folder/r.json"],
     ["--json", "does not exist"]),
    (["sim", "--scenario", "{d}/binary.yaml"], ["binary.yaml", "not a text file"]),
    (["sim", "--scenario", "{d}/folder"], ["folder", "is a directory"]),
    (["sim", "--scenario", "no-such-scenario"], ["no-such-scenario", "built in"]),
    (["campaign", "--scenario", "track-A", "--out", "{d}/a-file"], ["--out", "is a file"]),
    (["campaign", "--scenario", "track-A", "--out", "{d}/c", "--workers", "0"],
     ["--workers", "[1, 4096]"]),
    (["campaign", "--scenario", "track-A", "--out", "{d}/c", "--grid", "0x1x1x1"],
     ["--grid"]),
    (["sitl", "--with-serve", "--serve-config", "{d}/binary.yaml"],
     ["binary.yaml", "not a text file"]),
    (["sitl", "--with-serve", "--serve-log", "{d}/no-folder/s.jsonl"],
     ["--serve-log", "does not exist"]),
    (["sitl", "--dp", "0", "0", "0", "-5"], ["--dp", "payload mass"]),
    (["sitl", "--dp", "inf", "0", "0", "0"], ["--dp", "finite"]),
    (["sitl", "--connect", "tcp:1.2.3.4:5"], ["--connect", "udpin:HOST:PORT"]),
    (["sitl", "--log", "{d}/no-folder/x.jsonl"], ["--log", "does not exist"]),
    (["sitl", "--signing-key", "{d}/key-0644", "--signing-timestamp", "{d}/t"],
     ["--signing-key", "0644"]),
    (["sitl", "--signing-key", "{d}/key", "--signing-timestamp", "{d}/corrupt.ts"],
     ["--signing-timestamp", "corrupt"]),
    (["sitl", "--rate", "0"], ["--rate", "(0.0, 10000.0]"]),
    (["sitl", "--latency-ms", "-1"], ["--latency-ms", "[0.0, inf]"]),
    (["sitl", "--fault", "bogus"], ["--fault", "KIND:AT:DURATION"]),
    (["sitl", "--fault", "blackout:inf:1"], ["--fault", "must be finite"]),
    (["bench", "--timer-probe", "0"], ["--timer-probe", "(0.0, 100000.0]"]),
    (["bench", "--repeat", "0"], ["--repeat", "[1, inf]"]),
    (["bench", "--json", "{d}/folder"], ["--json", "is a directory"]),
]


@pytest.mark.parametrize("argv, words", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_and_exit_2(argv, words, bad, capsys):
    argv = [a.format(d=bad) for a in argv]
    try:
        rc = main(argv)
    except SystemExit as exc:            # argparse
        rc = exc.code
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert rc == 2, (rc, out.out, out.err)
    assert len(lines) == 1, lines
    assert "Traceback" not in out.err and out.out.count("\n") <= 1
    for word in words:
        assert word in lines[0], (word, lines[0])


def test_sitl_with_serve_exits_with_an_error_when_the_service_dies(tmp_path):
    import socket

    port = free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", port))                      # the service cannot start
        done = subprocess.run(CLI + ["sitl", "--with-serve", "--duration", "2", "--connect",
                                     f"udpout:127.0.0.1:{port}"],
                              env=ENV, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "the service exited with code 2" in done.stderr
    assert "already in use" in done.stderr


def _children(pid):
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(entry.name))
    return kids


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
def test_a_campaign_folder_is_locked_and_a_killed_campaign_leaves_no_workers(tmp_path):
    path = tmp_path / "short_aperture.yaml"
    path.write_text(SHORT_APERTURE)
    out = tmp_path / "camp"
    args = ["campaign", "--scenario", str(path), "--controllers", "mpc,st-mpc", "--grid",
            "3x1x1x3", "--workers", "1", "--out", str(out), "--progress-interval", "0",
            "--no-plots"]
    lock = lock_folder(str(out))                 # a campaign writing the folder
    second = subprocess.run(CLI + args, env=ENV, capture_output=True, text=True, timeout=120)
    lock.close()
    assert second.returncode == 2, second.stdout + second.stderr
    assert "another campaign" in second.stderr and str(out) in second.stderr
    assert not (out / "runs.csv").exists()       # nothing flown twice
    proc = subprocess.Popen(CLI + args, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        workers = []
        while time.monotonic() < deadline and proc.poll() is None:
            runs = out / "runs.csv"
            workers = [p for p in _children(proc.pid) if _alive(p)]
            if workers and runs.exists() and runs.read_text().count("\n") >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None and workers, "no worker seen before the campaign ended"
        os.kill(proc.pid, signal.SIGKILL)        # the parent only
        proc.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(p) for p in workers):
            time.sleep(0.1)
        assert not any(_alive(p) for p in workers), "workers outlived their campaign"
    finally:
        if proc.poll() is None:
            proc.kill()
        for p in _children(proc.pid):
            try:
                os.kill(p, signal.SIGKILL)
            except OSError:
                pass


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG, /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["kill", "term"])
def test_a_killed_faults_run_takes_its_flight_with_it(tmp_path, sig):
    """The run's vehicle and service live in a session of their own (a hung run is ended as
    a group): a faults run killed in flight must still take both with it (an orphaned
    lockstep vehicle once ran alone for 1 h 50 min)."""
    parent = subprocess.Popen(
        CLI + ["faults", "--scenario", "track-A",
         "--faults", "stop", "--times", "8", "--lockstep", "--out", str(tmp_path / "out")],
        env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    flight: list[int] = []
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and parent.poll() is None:
            vehicles = _children(parent.pid)
            services = [s for v in vehicles for s in _children(v)]
            if vehicles and services:
                flight = vehicles + services
                break
            time.sleep(0.2)
        assert flight, "the flight's two processes never came up"
        time.sleep(1.0)                       # in flight (an 8 s fault: well before it)
        parent.send_signal(sig)
        parent.wait(timeout=30)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(_alive(p) for p in flight):
            time.sleep(0.1)
        assert not any(_alive(p) for p in flight), [p for p in flight if _alive(p)]
        assert not (tmp_path / "out" / "runs" / "stop-8.json").exists()   # nothing recorded
    finally:
        for p in [parent.pid, *flight]:
            if _alive(p):
                os.kill(p, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG, /proc")
def test_a_child_that_dies_with_its_parent_ends_even_when_silent_and_in_its_own_session():
    # the orphan of 1 h 50 min wrote nothing (a broken pipe would have ended it): a silent
    # child in a session of its own must end once its parent is SIGKILLed
    code = ("import subprocess, sys, time\n"
            "from sitl.lifetime import die_with_parent\n"
            "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)'],\n"
            "                     start_new_session=True, preexec_fn=die_with_parent(),\n"
            "                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n"
            "print(p.pid, flush=True)\n"
            "time.sleep(120)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                              env=ENV)
    child = int(parent.stdout.readline())
    try:
        assert _alive(child)
        parent.kill()
        parent.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and _alive(child):
            time.sleep(0.05)
        assert not _alive(child)
    finally:
        if _alive(child):
            os.kill(child, signal.SIGKILL)
