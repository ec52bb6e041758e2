"""`flightctl faults`: argument checks and the per-kind summary (percentages, medians and
maxima recomputed here from the rows)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flightctl.cli import main
from sitl.faults import FaultRun, parse_list, parse_times, sitl_command, summarise

REPO = Path(__file__).resolve().parents[1]


def test_bad_fault_names_and_times_are_one_line_errors(capsys):
    assert main(["faults", "--scenario", "track-A", "--faults", "stop,melt", "--times", "1",
                 "--out", "/tmp/unused-faults-dir"]) == 2
    err = capsys.readouterr().err
    assert "--faults" in err and "melt" in err and "stop" in err
    with pytest.raises(Exception, match="--times"):
        parse_times("1,x")
    with pytest.raises(Exception, match="--times"):
        parse_times("-1")
    assert parse_list("stop, kill", "faults", ("stop", "kill")) == ["stop", "kill"]


def test_a_run_is_the_two_process_sitl_with_its_fault():
    cmd = sitl_command(FaultRun("kill", 2.5), "track-B", "mpc", (0.02, -0.02, 0, 0.05),
                       "out.json", "config/flightctl.yaml", lockstep=True)
    assert cmd[cmd.index("--kill-serve-at") + 1] == "2.5" and "--with-serve" in cmd
    assert cmd[cmd.index("--serve-controller") + 1] == "mpc" and "--lockstep" in cmd
    cmd = sitl_command(FaultRun("freeze", 3), "track-A", "st-mpc", None, "o.json", "c.yaml")
    assert cmd[cmd.index("--fault") + 1] == "freeze:3:1000" and "--dp" not in cmd


def test_summary_per_kind():
    rows = [dict(kind="stop", outcome=o, reaction_ms=r, touchdown_vertical_m_s=v,
                 touchdown_horizontal_m_s=h, max_tilt_deg_after_fault=t)
            for o, r, v, h, t in [("landed", 60, 0.5, 0.2, 10), ("landed", 80, 0.6, 0.4, 30),
                                  ("crashed", 100, 3.0, 1.5, 120), ("completed", None, None,
                                                                    None, 5)]]
    (s,) = summarise(rows, ["stop", "kill"])
    assert s["runs"] == 4 and s["landed_pct"] == 50 and s["crashed_pct"] == 25
    assert s["completed_pct"] == 25 and s["timeout_pct"] == 0
    assert s["reaction_median_ms"] == 80 and s["reaction_max_ms"] == 100
    assert s["vertical_median_m_s"] == 0.6 and s["vertical_max_m_s"] == 3.0
    assert s["tilt_max_deg"] == 120


def test_a_flight_that_ends_before_its_fault_is_flown_again_then_not_judged(tmp_path,
                                                                          monkeypatch):
    import sitl.faults as faults
    early = {"outcome": "crashed", "fault_windows": [], "flight_time_s": 0.58,
             "event": "aperture_violation"}
    judged = {"outcome": "landed", "fault_windows": [{"kind": "stop", "on": True}]}
    assert faults.before_fault(early) and not faults.before_fault(judged)
    flown = []

    def fake(run, *args):
        flown.append(run.name)
        return dict(early if len(flown) < 3 else judged, run={"kind": run.kind,
                                                               "at_s": run.at_s})
    monkeypatch.setattr(faults, "_fly_once", fake)
    (tmp_path / "runs").mkdir()
    rec = faults.fly(FaultRun("stop", 2.25), tmp_path, "aperture", "st-mpc", None, "c.yaml")
    assert flown == ["stop-2.25"] * 3 and rec["outcome"] == "landed"
    assert rec["run"]["attempts"] == 3
    # a kept record is not flown again; one still ending early after the re-flights is kept
    # as it is, and left out of the percentages
    assert faults.fly(FaultRun("stop", 2.25), tmp_path, "aperture", "st-mpc", None,
                      "c.yaml")["outcome"] == "landed" and len(flown) == 3
    flown.clear()
    monkeypatch.setattr(faults, "_fly_once", lambda run, *a: dict(early, run={}))
    rec = faults.fly(FaultRun("kill", 1.0), tmp_path, "aperture", "st-mpc", None, "c.yaml")
    assert rec["run"]["attempts"] == 1 + faults.REFLIGHTS
    rows = [dict(kind="kill", outcome="landed", judged=True, reaction_ms=100,
                 touchdown_vertical_m_s=0.5, touchdown_horizontal_m_s=0.1,
                 max_tilt_deg_after_fault=10), dict(kind="kill", outcome="crashed",
                                                    judged=False, reaction_ms=None,
                                                    touchdown_vertical_m_s=None,
                                                    touchdown_horizontal_m_s=None,
                                                    max_tilt_deg_after_fault=None)]
    (s,) = summarise(rows, ["kill"])
    assert s["runs"] == 1 and s["not_judged"] == 1 and s["landed_pct"] == 100


def _children(pid: int) -> list[int]:
    """The processes whose parent is `pid` (from /proc)."""
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(entry))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")          # a zombie has ended; only its reaping is left


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG, /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["kill", "term"])
def test_a_killed_faults_run_takes_its_flight_with_it(tmp_path, sig):
    """The run's vehicle and service live in a session of their own (a hung run is ended as
    a group): a faults run killed in flight must still take both with it (an orphaned
    lockstep vehicle once ran alone for 1 h 50 min)."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    parent = subprocess.Popen(
        [sys.executable, "-m", "flightctl.cli", "faults", "--scenario", "track-A",
         "--faults", "stop", "--times", "8", "--lockstep", "--out", str(tmp_path / "out")],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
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
                              env=dict(os.environ, PYTHONPATH=str(REPO)))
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
