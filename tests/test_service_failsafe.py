"""The failsafe state machine: unit tests of each transition, then two real processes
(real time, loopback UDP) with odometry stopped and NaN odometry injected by the plant."""

import itertools
import json
import math
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from flightctl.service.config import FailsafeConfig
from flightctl.service.estimate import EstimateState
from flightctl.service.failsafe import Cause, Failsafe, Mode

REPO = Path(__file__).resolve().parents[1]
HOVER, N = 0.7, 5


def machine(**kw) -> Failsafe:
    fs = Failsafe(FailsafeConfig(**kw), N, HOVER)
    fs.arm(0.0)
    return fs


def cycle(fs, t, ok, qp_ok=True, u=(0.8, 0.8, 0.8, 0.8)):
    d = fs.begin_cycle(t, EstimateState.VALID if ok else EstimateState.STALE)
    if d.run_controller:
        fs.after_feedback(t, qp_ok)
    u, armed = fs.command(u if d.run_controller else None)
    if armed:
        fs.sent(u)
    return (u, armed), d


def test_disarmed_sends_zero_and_does_not_run():
    fs = Failsafe(FailsafeConfig(), N, HOVER)
    (u, armed), d = cycle(fs, 0.0, True)
    assert not armed and u == [0.0] * 4 and not d.run_controller


def test_stale_ladder_hold_hover_descent_disarm():
    fs = machine(hold_periods=1, hover_s=0.1, descent_timeout_s=0.2)
    cycle(fs, 0.00, True)
    (u, _), _ = cycle(fs, 0.02, False)
    assert fs.mode is Mode.HOLD and u == [0.8] * 4          # last valid command
    (u, _), _ = cycle(fs, 0.04, False)
    assert fs.mode is Mode.HOVER and u == [HOVER] * 4       # nominal-model hover
    t = 0.04
    while fs.mode is Mode.HOVER:
        t += 0.02
        cycle(fs, t, False)
    assert fs.mode is Mode.DESCENT and fs.command(None)[0] == [0.9 * HOVER] * 4
    while fs.mode is Mode.DESCENT:
        t += 0.02
        cycle(fs, t, False)
    assert fs.mode is Mode.DISARMED and fs.command(None) == ([0.0] * 4, False)
    assert t == pytest.approx(0.04 + 0.1 + 0.2 + 0.02, abs=0.021)
    (u, armed), d = cycle(fs, t + 0.02, True)               # no recovery without arming
    assert not armed and not d.run_controller


def test_hold_recovers_at_once_when_the_estimate_returns():
    fs = machine()
    cycle(fs, 0.0, True)
    cycle(fs, 0.02, False)
    (u, armed), d = cycle(fs, 0.04, True)
    assert fs.mode is Mode.NOMINAL and d.run_controller and not d.reinitialise


def test_recovery_from_hover_needs_n_valid_estimates_and_reinitialises():
    fs = machine(recovery_valid_estimates=3, hover_s=1.0)
    cycle(fs, 0.0, True)
    cycle(fs, 0.02, False)
    cycle(fs, 0.04, False)
    assert fs.mode is Mode.HOVER
    decisions = [cycle(fs, 0.06 + 0.02 * i, ok)[1] for i, ok in
                 enumerate([True, True, False, True, True])]
    assert not any(d.run_controller or d.reinitialise for d in decisions)  # gap: recount
    (u, _), d = cycle(fs, 0.2, True)
    assert d.reinitialise and not d.run_controller and u == [HOVER] * 4
    fs.recovered(0.2)
    (u, _), d = cycle(fs, 0.22, True)
    assert d.run_controller and fs.mode is Mode.NOMINAL


def test_qp_failures_use_the_shifted_solution_for_n_minus_1_cycles():
    fs = machine(hover_s=1.0)
    for i in range(N - 1):
        (u, _), _ = cycle(fs, 0.02 * i, True, qp_ok=False, u=(0.9,) * 4)
        assert fs.mode is Mode.FALLBACK and u == [0.9] * 4
    cycle(fs, 0.1, True, qp_ok=False)
    assert fs.mode is Mode.HOLD
    (u, _), d = cycle(fs, 0.12, True)                        # valid estimate, still ladder
    assert fs.mode is Mode.HOVER and not d.run_controller


def test_causes_are_enums_and_only_a_lost_estimate_comes_back_at_once():
    fs = machine()
    cycle(fs, 0.0, True)
    fs.begin_cycle(0.02, EstimateState.INVALID)
    assert fs.mode is Mode.HOLD and fs.cause is Cause.ESTIMATE_INVALID
    fs.begin_cycle(0.04, EstimateState.VALID)
    assert fs.mode is Mode.NOMINAL and fs.cause is Cause.ESTIMATE_BACK
    fs.command_rejected(0.06)                 # a non-finite command: no quick way back
    assert fs.mode is Mode.HOLD and fs.cause is Cause.NON_FINITE_COMMAND
    fs.begin_cycle(0.08, EstimateState.VALID)
    assert fs.mode is Mode.HOVER and fs.cause is Cause.NON_FINITE_COMMAND
    assert [(t.old, t.new, t.cause) for t in fs.transitions][-2:] == [
        (Mode.NOMINAL, Mode.HOLD, Cause.NON_FINITE_COMMAND),
        (Mode.HOLD, Mode.HOVER, Cause.NON_FINITE_COMMAND)]


# -- two processes ----------------------------------------------------------------------


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_pair(tmp_path, serve_args, sitl_args, timeout=60):
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cli = [sys.executable, "-m", "flightctl.cli"]
    serve_log, sitl_log = tmp_path / "serve.jsonl", tmp_path / "sitl.jsonl"
    serve = subprocess.Popen(
        cli + ["serve", "--config", str(REPO / "config" / "flightctl.yaml"),
               "--device", f"udpin:127.0.0.1:{port}", "--log", str(serve_log)] + serve_args,
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sitl = subprocess.run(
        cli + ["sitl", "--connect", f"udpout:127.0.0.1:{port}", "--log", str(sitl_log)]
        + sitl_args, env=env, capture_output=True, text=True, timeout=timeout)
    out, _ = serve.communicate(timeout=timeout)
    return serve.returncode, out, sitl, read(serve_log), read(sitl_log)


def read(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def test_odometry_stop_and_nan_two_processes(tmp_path):
    rc, out, sitl, serve_recs, sitl_recs = run_pair(
        tmp_path, ["--arm", "--duration", "3.7"],
        ["--scenario", "track-A", "--duration", "3.5", "--fault", "stop:1.2:0.3",
         "--fault", "nan:2.3:0.06"])
    assert rc == 0, out
    cycles = [r for r in serve_recs if "k" in r]
    # never a NaN or out-of-range command, whatever happened
    for r in cycles:
        assert all(math.isfinite(w) and 0.0 <= w <= 1100.0 for w in r["command_rad_s"]), r
    windows = sitl_recs[-1]["summary"]["fault_windows"]
    stop_on = next(w["wall"] for w in windows if w["kind"] == "stop" and w["on"])
    # Judged on the service's own clock (the age of its estimate), not on the plant's: on a
    # loaded machine the plant process can be descheduled for tens of ms before its stop
    # window opens, which moves the last odometry earlier than `stop_on`.
    armed = [r for r in cycles if r["armed"] and r["k"] > 0]
    # the controller never runs on an estimate that is not valid
    assert not [r for r in armed if r["mode"] == "nominal" and r["estimate"] != "valid"]
    # the failsafe never acts without cause: each non-nominal episode starts at a cycle that
    # saw a stale or invalid estimate
    for prev, r in itertools.pairwise(armed):
        if r["mode"] != "nominal" and prev["mode"] == "nominal":
            assert r["estimate"] != "valid", (prev, r)
    first_i = next(i for i, r in enumerate(cycles)
                   if r["tick_s"] > stop_on and r["estimate"] == "stale")
    first_stale, before = cycles[first_i], cycles[first_i - 1]
    # stale means older than stale_after_s (0.1 s), and the ladder starts with a hold
    assert first_stale["estimate_age_ms"] > 100.0 and before["estimate_age_ms"] <= 100.0
    # in failsafe within 150 ms of the last odometry the service read, plus however late
    # the OS woke the loop for that tick (the loop's own jitter, measured elsewhere)
    late_ms = (first_stale["tick_s"] - first_stale["deadline_s"]) * 1e3
    assert first_stale["estimate_age_ms"] <= 150.0 + late_ms, first_stale
    if before["mode"] == "nominal":
        assert first_stale["mode"] == "hold", first_stale
    # within a bound that only a gross stall of the plant process would break
    assert first_stale["tick_s"] - stop_on <= 0.5, first_stale
    # recovery only as documented: in the 5th fresh valid estimate in a row the ladder
    # command is sent and the controller re-initialised; nominal from the next cycle
    rec_i = next(i for i, r in enumerate(cycles) if r["tick_s"] > stop_on and r["reinitialised"])
    streak = cycles[rec_i - 4:rec_i + 1]
    assert all(r["estimate"] == "valid" and r["mode"] in ("hover", "descent")
               for r in streak[:-1]), streak
    assert streak[-1]["estimate"] == "valid" and streak[-1]["flight_t_s"] is None
    # not earlier than documented: at least 5 valid estimates since the odometry came back
    # (a cycle can see a valid but not new estimate on a loaded machine, so count, do not
    # require the cycle before the streak to be invalid)
    stop_off = next(w["wall"] for w in windows if w["kind"] == "stop" and not w["on"])
    assert sum(r["estimate"] == "valid" for r in cycles[:rec_i + 1]
               if r["tick_s"] >= stop_off) >= 5
    assert cycles[rec_i + 1]["mode"] == "nominal" and cycles[rec_i + 1]["flight_t_s"]
    # NaN odometry is rejected (counted) and makes the estimate invalid -> hold
    nan_on = next(w["wall"] for w in windows if w["kind"] == "nan" and w["on"])
    nan_off = next(w["wall"] for w in windows if w["kind"] == "nan" and not w["on"])
    assert any(r["estimate"] == "invalid" and r["mode"] == "hold" for r in cycles
               if nan_on <= r["tick_s"] <= nan_off + 0.3)
    summary = serve_recs[-1]
    assert summary["extra"]["odometry rejected"].get("non_finite", 0) > 0
    # back to nominal after the NaN episode (judged well before the plant process ends:
    # the service outlives it, and its last cycles rightly see a stale estimate)
    after = [r for r in cycles if nan_off + 0.5 <= r["tick_s"] <= nan_off + 0.8]
    assert after and all(r["mode"] == "nominal" for r in after), after
    # Not asserted: that the plant survives. The ladder is open loop (no attitude damping),
    # and on a loaded machine the plant may miss its deadlines and fall during it.
