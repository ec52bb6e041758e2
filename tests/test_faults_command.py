"""`flightctl faults`: argument checks and the per-kind summary (percentages, medians and
maxima recomputed here from the rows)."""

import pytest

from flightctl.cli import main
from sitl.faults import FaultRun, parse_list, parse_times, sitl_command, summarise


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

