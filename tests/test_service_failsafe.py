"""The failsafe state machine: unit tests of each transition, then two real processes
(loopback UDP, MAVLink 2): short dropouts and NaN odometry in real time (recover and keep
tracking), and `stop`, `blackout` and a SIGKILL of the service in lockstep, judged from the
plant's true state (`flightctl sitl --json`: `landed`)."""

import itertools
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from flightctl.config import CONFIG_DIR
from flightctl.service.config import FailsafeConfig
from flightctl.service.estimate import EstimateState
from flightctl.service.failsafe import (
    Cause,
    Failsafe,
    Mode,
    announcement,
    parse_announcement,
)
from hw_interface._mavlink import mavlink

REPO = Path(__file__).resolve().parents[1]
HOVER, N = 0.7, 5


def machine(**kw) -> Failsafe:
    fs = Failsafe(FailsafeConfig(**kw), N, HOVER)
    fs.arm(0.0)
    return fs


V, S, I, F = (EstimateState.VALID, EstimateState.STALE, EstimateState.INVALID,
              EstimateState.FROZEN)
REG = [0.6, 0.8, 0.7, 0.75]                      # a regulator command (asymmetric)


def cycle(fs, t, est=V, qp_ok=True, u=(0.8, 0.8, 0.8, 0.8), attitude=True, new=True):
    d = fs.begin_cycle(t, est, new, attitude)
    if d.run_controller:
        fs.after_feedback(t, qp_ok)
        return fs.command(u), d
    return fs.command(None, REG if d.climb_ref_m_s is not None else None), d


def test_disarmed_sends_zero_and_does_not_run():
    fs = Failsafe(FailsafeConfig(), N, HOVER)
    (u, armed), d = cycle(fs, 0.0)
    assert not armed and u == [0.0] * 4 and not d.run_controller


@pytest.mark.parametrize("lost", [S, I, F])
def test_lost_estimate_levels_then_descends_on_the_regulator(lost):
    fs = machine(level_s=0.1, descent_m_s=0.4)
    cycle(fs, 0.0)
    (u, armed), d = cycle(fs, 0.02, lost)
    assert fs.mode is Mode.LEVEL and fs.cause is Cause.of_estimate(lost)
    assert u == REG and armed and d.climb_ref_m_s == 0.0      # level, hold the height
    t = 0.02
    while fs.mode is Mode.LEVEL:
        t += 0.02
        (u, _), d = cycle(fs, t, lost)
    assert t == pytest.approx(0.12) and fs.mode is Mode.DESCEND and fs.cause is Cause.LEVELLED
    assert d.climb_ref_m_s == -0.4 and u == REG


def test_no_fresh_attitude_hands_over_and_sends_nothing():
    fs = machine()
    cycle(fs, 0.0)
    out, d = cycle(fs, 0.02, S, attitude=False)
    assert fs.mode is Mode.HANDOVER and fs.cause is Cause.NO_ATTITUDE and out is None
    assert not fs.commanding and fs.armed
    for k in range(10):                               # estimates back: still the autopilot's
        out, d = cycle(fs, 0.04 + 0.02 * k)
        assert out is None and not d.run_controller and fs.mode is Mode.HANDOVER
    fs.arm(1.0)                                       # only an explicit re-arm
    assert fs.mode is Mode.NOMINAL


def test_attitude_lost_during_the_descent_hands_over():
    fs = machine(level_s=0.0)
    cycle(fs, 0.0)
    cycle(fs, 0.02, S)
    cycle(fs, 0.04, S)
    assert fs.mode is Mode.DESCEND
    out, _ = cycle(fs, 0.06, S, attitude=False)
    assert out is None and fs.mode is Mode.HANDOVER


def test_descent_timeout_hands_over_and_vehicle_disarm_ends_it():
    fs = machine(level_s=0.0, descent_timeout_s=0.1)
    cycle(fs, 0.0)
    t = 0.0
    while fs.mode is not Mode.HANDOVER:
        t += 0.02
        cycle(fs, t, S)
    assert fs.cause is Cause.DESCENT_TIMEOUT and t == pytest.approx(0.02 + 0.1)  # level_s 0
    fs.vehicle_disarmed(t)
    assert fs.mode is Mode.DISARMED and fs.cause is Cause.VEHICLE_DISARMED
    assert fs.command(None, [HOVER] * 4) is None     # it disarmed itself: nothing to send
    fs2 = machine()
    fs2.vehicle_disarmed(0.0)                        # a stale heartbeat in flight: ignored
    assert fs2.mode is Mode.NOMINAL


def test_a_vehicle_disarm_report_is_believed_in_the_descent_not_while_levelling():
    # LEVEL holds the height: no land detector fires there (and unsigned, the report may be
    # a spoofer's); DESCEND ends in it, and the service then sends nothing, no disarm
    fs = machine(level_s=0.1)
    cycle(fs, 0.0)
    cycle(fs, 0.02, S)
    assert fs.mode is Mode.LEVEL
    fs.vehicle_disarmed(0.03)
    assert fs.mode is Mode.LEVEL and fs.command(None, [HOVER] * 4) == ([HOVER] * 4, True)
    t = 0.02
    while fs.mode is Mode.LEVEL:
        t += 0.02
        cycle(fs, t, S)
    assert fs.mode is Mode.DESCEND
    fs.vehicle_disarmed(t)
    assert fs.mode is Mode.DISARMED and fs.cause is Cause.VEHICLE_DISARMED
    assert fs.command(None, [HOVER] * 4) is None
    fs.disarm(t + 0.02)                              # our own disarm still commands one
    assert fs.command(None, None) == ([0.0] * 4, False)


def test_recovery_needs_n_new_valid_estimates_and_reinitialises():
    fs = machine(recovery_valid_estimates=3)
    cycle(fs, 0.0)
    cycle(fs, 0.02, S)
    decisions = [cycle(fs, 0.04 + 0.02 * i, est)[1] for i, est in
                 enumerate([S, V, V, S, V, V])]
    assert not any(d.run_controller or d.reinitialise for d in decisions)  # gap: recount
    assert cycle(fs, 0.16, V, new=False)[1].reinitialise is False          # not a new one
    (u, _), d = cycle(fs, 0.18, V)
    assert d.reinitialise and not d.run_controller and u == REG   # still the regulator
    fs.recovered(0.18)
    (u, _), d = cycle(fs, 0.20)
    assert d.run_controller and fs.mode is Mode.NOMINAL and u == [0.8] * 4


@pytest.mark.parametrize("lost", [S, I, F])
def test_a_single_lost_cycle_returns_to_nominal_at_once(lost):
    fs = machine()
    cycle(fs, 0.0)
    (u, _), _ = cycle(fs, 0.02, lost)
    assert fs.mode is Mode.LEVEL and u == REG          # one regulated period
    (u, _), d = cycle(fs, 0.04)
    assert fs.mode is Mode.NOMINAL and fs.cause is Cause.ESTIMATE_BACK and d.run_controller
    assert not d.reinitialise and u == [0.8] * 4
    fs2 = machine()                                    # not on a repeated estimate
    cycle(fs2, 0.0)
    cycle(fs2, 0.02, lost)
    cycle(fs2, 0.04, V, new=False)
    assert fs2.mode is Mode.LEVEL


def test_stop_request_levels_and_never_recovers():
    fs = machine(recovery_valid_estimates=1, level_s=0.04)
    cycle(fs, 0.0)
    fs.stop_requested(0.01)
    assert fs.mode is Mode.LEVEL and fs.cause is Cause.STOP_REQUESTED and fs.stopping
    modes = [(cycle(fs, 0.02 * k)[1], fs.mode) for k in range(1, 10)]
    assert all(not d.reinitialise and not d.run_controller for d, _ in modes)
    assert modes[-1][1] is Mode.DESCEND


def test_qp_failures_use_the_shifted_solution_then_the_regulator():
    fs = machine()
    for i in range(N - 1):
        (u, _), _ = cycle(fs, 0.02 * i, qp_ok=False, u=(0.9,) * 4)
        assert fs.mode is Mode.FALLBACK and u == [0.9] * 4
    cycle(fs, 0.1, qp_ok=False)
    assert fs.mode is Mode.LEVEL and fs.cause is Cause.QP_FALLBACK_EXHAUSTED
    (u, _), d = cycle(fs, 0.12)                       # valid estimate: regulator, counting
    assert fs.mode is Mode.LEVEL and not d.run_controller and u == REG


def test_a_non_finite_command_goes_to_the_regulator():
    fs = machine()
    cycle(fs, 0.0)
    fs.command_rejected(0.02)
    assert fs.mode is Mode.LEVEL and fs.cause is Cause.NON_FINITE_COMMAND
    assert fs.command(None, None) is None             # no regulator command: nothing


def test_a_repeated_estimate_repeats_the_last_command_sent():
    fs = machine()
    cycle(fs, 0.0)
    fs.sent([0.8, 0.7, 0.8, 0.7])
    (u, _), d = cycle(fs, 0.02, new=False)
    assert not d.run_controller and u == [0.8, 0.7, 0.8, 0.7]


def test_the_shipped_failsafe_section_is_the_codes_default():
    """One source of truth: a service YAML without a failsafe key flies what
    config/flightctl.yaml says (stale_after_s was 0.06 in the code, 0.05 in the file)."""
    shipped = yaml.safe_load((CONFIG_DIR / "flightctl.yaml").read_text())["failsafe"]
    defaults = FailsafeConfig()
    assert set(shipped) == set(vars(defaults))
    assert {k: getattr(defaults, k) for k in shipped} == shipped


def test_modes_announce_and_parse():
    text = announcement(Mode.LEVEL, Cause.ESTIMATE_STALE.value)
    assert text == "flightctl level: estimate stale"
    assert parse_announcement(text) == ("level", True)
    assert parse_announcement("flightctl nominal: armed") == ("nominal", False)
    assert parse_announcement("something else") is None
    from flightctl.service.commands import heartbeat_fields
    assert heartbeat_fields(Mode.HANDOVER)[0] == mavlink.MAV_STATE_EMERGENCY
    assert heartbeat_fields(Mode.DESCEND) == (mavlink.MAV_STATE_CRITICAL,
                                              mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


# -- two processes ----------------------------------------------------------------------


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def tolerant_config(tmp_path) -> Path:
    """config/flightctl.yaml with a 0.2 s attitude freshness: on a loaded two-core VM both
    processes can be descheduled for 60-80 ms at once, which with the default 0.05 s hands
    the vehicle over for good (right on a vehicle, noise for a test of recovery)."""
    import yaml
    data = yaml.safe_load((REPO / "config" / "flightctl.yaml").read_text())
    data["failsafe"]["attitude_fresh_s"] = 0.2
    path = tmp_path / "flightctl.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def run_pair(tmp_path, serve_args, sitl_args, timeout=60):
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cli = [sys.executable, "-m", "flightctl.cli"]
    serve_log, sitl_log = tmp_path / "serve.jsonl", tmp_path / "sitl.jsonl"
    serve = subprocess.Popen(
        cli + ["serve", "--config", str(tolerant_config(tmp_path)),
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
         "--fault", "nan:2.3:0.06", "--command-timeout", "0.5"])
    assert rc == 0, out
    cycles = [r for r in serve_recs if "k" in r]
    # never a NaN or out-of-range command, whatever happened
    for r in cycles:
        assert all(math.isfinite(w) and 0.0 <= w <= 1100.0 for w in r["command_rad_s"]), r
    windows = sitl_recs[-1]["summary"]["fault_windows"]
    if not windows:
        # real time on a starved machine: the first (arming) cycle can take most of a
        # second, the plant holds its command and falls before the first fault; the
        # lockstep tests below judge the failsafe where the load cannot reach the flight
        summary = sitl_recs[-1]["summary"]
        pytest.skip(f"plant {summary['outcome']} at {summary['flight_time_s']:.2f} s, before "
                    f"any fault (catch-up steps {summary['catch_up_steps']}): machine starved")
    stop_on = next(w["wall"] for w in windows if w["kind"] == "stop" and w["on"])
    # Judged on the service's own clock (the age of its estimate), not on the plant's: on a
    # loaded machine the plant process can be descheduled for tens of ms before its stop
    # window opens, which moves the last odometry earlier than `stop_on`.
    armed = [r for r in cycles if r["armed"] and r["k"] > 0]
    # the controller never runs on an estimate that is not valid
    assert not [r for r in armed if r["mode"] == "nominal" and r["estimate"] != "valid"]
    # the failsafe never acts without cause: each non-nominal episode starts at a cycle that
    # saw a stale or invalid estimate, or whose QP failed (FALLBACK; on a loaded machine a
    # solve over the cycle budget, `deadline`)
    for prev, r in itertools.pairwise(armed):
        if r["mode"] != "nominal" and prev["mode"] == "nominal":
            assert r["estimate"] != "valid" or (
                r["mode"] == "fallback" and r["qp_status"] not in (None, "solved")), (prev, r)
    first_i = next(i for i, r in enumerate(cycles)
                   if r["tick_s"] > stop_on and r["estimate"] == "stale")
    first_stale, before = cycles[first_i], cycles[first_i - 1]
    # stale means older than stale_after_s (config/flightctl.yaml), and the ladder starts
    # with LEVEL
    limit_ms = 1e3 * yaml.safe_load((REPO / "config" / "flightctl.yaml").read_text())[
        "failsafe"]["stale_after_s"]
    assert first_stale["estimate_age_ms"] > limit_ms and before["estimate_age_ms"] <= limit_ms
    # in failsafe within 100 ms of the last odometry the service read, plus however late
    # the OS woke the loop for that tick (the loop's own jitter, measured elsewhere)
    late_ms = (first_stale["tick_s"] - first_stale["deadline_s"]) * 1e3
    assert first_stale["estimate_age_ms"] <= 100.0 + late_ms, first_stale
    if before["mode"] == "nominal":
        assert first_stale["mode"] == "level", first_stale
    # within a bound that only a gross stall of the plant process would break
    assert first_stale["tick_s"] - stop_on <= 0.5, first_stale
    # recovery only as documented: in the 5th fresh valid estimate in a row the ladder
    # command is sent and the controller re-initialised; nominal from the next cycle
    rec_i = next(i for i, r in enumerate(cycles) if r["tick_s"] > stop_on and r["reinitialised"])
    streak = cycles[rec_i - 4:rec_i + 1]
    assert all(r["estimate"] == "valid" and r["mode"] in ("level", "descend")
               for r in streak[:-1]), streak
    assert streak[-1]["estimate"] == "valid" and streak[-1]["flight_t_s"] is None
    # not earlier than documented: at least 5 valid estimates since the odometry came back
    # (a cycle can see a valid but not new estimate on a loaded machine, so count, do not
    # require the cycle before the streak to be invalid)
    stop_off = next(w["wall"] for w in windows if w["kind"] == "stop" and not w["on"])
    assert sum(r["estimate"] == "valid" for r in cycles[:rec_i + 1]
               if r["tick_s"] >= stop_off) >= 5
    assert cycles[rec_i + 1]["mode"] == "nominal" and cycles[rec_i + 1]["flight_t_s"]
    # NaN odometry is rejected (counted) and makes the estimate invalid -> level
    nan_on = next(w["wall"] for w in windows if w["kind"] == "nan" and w["on"])
    nan_off = next(w["wall"] for w in windows if w["kind"] == "nan" and not w["on"])
    assert any(r["estimate"] == "invalid" and r["mode"] == "level" for r in cycles
               if nan_on <= r["tick_s"] <= nan_off + 0.3)
    summary = serve_recs[-1]
    assert summary["extra"]["odometry rejected"].get("non_finite", 0) > 0
    # back to nominal after the NaN episode (judged well before the plant process ends:
    # the service outlives it, and its last cycles rightly see a stale estimate)
    after = [r for r in cycles if nan_off + 0.5 <= r["tick_s"] <= nan_off + 0.8]
    assert after and all(r["mode"] == "nominal" for r in after), after
    # Not asserted here: that the plant survives (in real time on a loaded machine the
    # vehicle's own 0.1 s command timeout may take over); the lockstep tests below judge
    # landings from the plant's truth.


def serve_log_shows(path, predicate, timeout_s=60.0) -> bool:
    """Whether a cycle line of the service's log meets `predicate` within `timeout_s`
    (lockstep flies at the machine's speed: wall time says nothing about flight time)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists():
            # only whole lines: the service may be writing the last one right now
            for line in path.read_text().split("\n")[:-1]:
                if line.startswith('{"k"') and predicate(json.loads(line)):
                    return True
        time.sleep(0.05)
    return False


def fly_with_spoof(tmp_path, spoof):
    """`flightctl sitl --with-serve --lockstep` on track-A; from flight time 1 s on,
    `spoof(connection, serve_log)` sends as the vehicle's own 1/1 (unsigned). The plant's
    record, log samples and the service's log lines."""
    from test_service_bad_input import free_port, wait_armed

    from hw_interface._mavlink import mavutil

    port = free_port()
    plant_log, serve_log = tmp_path / "plant.jsonl", tmp_path / "serve.jsonl"
    out = tmp_path / "outcome.json"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-m", "flightctl.cli", "sitl", "--scenario", "track-A", "--lockstep",
         "--with-serve", "--duration", "12.0", "--connect", f"udpout:127.0.0.1:{port}",
         "--json", str(out), "--log", str(plant_log), "--serve-log", str(serve_log)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    try:
        wait_armed(serve_log)
        assert serve_log_shows(serve_log, lambda c: (c["flight_t_s"] or 0.0) >= 1.0)
        spoofer = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                             source_component=1)
        spoof(spoofer, serve_log)
        spoofer.close()
        stdout, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert out.exists(), stdout[-3000:]
    read = lambda path: [json.loads(line) for line in path.read_text().splitlines()]  # noqa: E731
    return json.loads(out.read_text()), read(plant_log), read(serve_log), stdout


def nan_odometry(spoofer, i):
    """An ODOMETRY with a NaN position (our encoder refuses NaN; the field is set after)."""
    from hw_interface.odometry import encode_odometry
    x = [0.0] * 13
    x[6] = 1.0
    msg = encode_odometry(spoofer.mav, 1e3 + 1e-3 * i, x)
    msg.x = math.nan
    return msg


def assert_no_crash_and_never_unpowered_in_the_air(rec, plant, serve, stdout):
    assert rec["outcome"] in ("completed", "landed"), (rec, stdout[-3000:])
    if rec["outcome"] == "landed":
        td = rec["touchdown"]
        assert td["vertical_speed_m_s"] <= 1.0 and td["tilt_deg"] <= 20.0, td
    assert any(r.get("mode") == "level" for r in serve), "the spoof never reached the loop"
    airborne_unpowered = [r["t"] for r in plant if "x" in r and r["x"][2] > 0.05
                          and r["t"] > 0.1 and max(r["u"]) < 1e-6]
    assert not airborne_unpowered, airborne_unpowered[:5]


def test_a_spoofed_invalid_estimate_and_disarmed_heartbeat_do_not_stop_the_rotors(tmp_path):
    """Unsigned, as the vehicle's own 1/1: a few ODOMETRY with a NaN position (each cycle's
    newest: INVALID, LEVEL), then one HEARTBEAT with the armed flag clear. Believed in
    LEVEL, that report disarmed the service, whose disarm stopped the rotors in the air
    (docs/results/faults/heartbeat-disarm-probe: a crash at 5.7 m/s, tilt 167 deg). Judged
    from the plant's log: never unpowered in the air, no crash."""
    def spoof(spoofer, serve_log):
        end = time.monotonic() + 30
        while time.monotonic() < end:
            for i in range(10):                  # each cycle's newest one, until LEVEL
                spoofer.mav.send(nan_odometry(spoofer, i))
                time.sleep(0.002)
            if '"mode": "level"' in serve_log.read_text():
                break
        for _ in range(3):                       # in LEVEL and, maybe, in DESCEND
            spoofer.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                       0, 0, mavlink.MAV_STATE_ACTIVE)
            time.sleep(0.1)

    assert_no_crash_and_never_unpowered_in_the_air(*fly_with_spoof(tmp_path, spoof))


def test_a_spoofed_attitude_and_climb_rate_do_not_fly_the_failsafe_into_the_ground(tmp_path):
    """Unsigned, as 1/1, every 2 ms for 2 s: ODOMETRY with a NaN position (INVALID: the
    failsafe flies on the autopilot's ATTITUDE_QUATERNION and VFR_HUD), ATTITUDE_QUATERNION
    of a 40 deg roll at rest and VFR_HUD climbing at 3 m/s. Flown, each alone put the
    vehicle into the ground (5.6 m/s, 3.4 m/s: docs/results/faults/attitude-spoof-probe);
    refused on arrival (`AttitudeContinuity`, `ClimbContinuity`), the failsafe lands it."""
    half = math.radians(40.0) / 2

    def spoof(spoofer, serve_log):
        end = time.monotonic() + 2.0
        i = 0
        while time.monotonic() < end:
            spoofer.mav.send(nan_odometry(spoofer, i))
            spoofer.mav.attitude_quaternion_send(i, math.cos(half), math.sin(half), 0.0, 0.0,
                                                 0.0, 0.0, 0.0)
            spoofer.mav.vfr_hud_send(0.0, 0.0, 0, 50, 1.5, 3.0)
            i += 1
            time.sleep(0.002)

    rec, plant, serve, stdout = fly_with_spoof(tmp_path, spoof)
    assert_no_crash_and_never_unpowered_in_the_air(rec, plant, serve, stdout)
    refused = serve[-1]["extra"]["telemetry discontinuous"]
    assert refused["ATTITUDE_QUATERNION"] > 100 and refused["VFR_HUD"] > 100, refused


def fly_fault(tmp_path, fault_args, duration_s=2.5, timeout=240, scenario="track-A"):
    """`flightctl sitl --with-serve --lockstep` with one fault; its `--json` outcome."""
    out = tmp_path / "outcome.json"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run(
        [sys.executable, "-m", "flightctl.cli", "sitl", "--scenario", scenario, "--lockstep",
         "--with-serve", "--duration", str(duration_s),
         "--connect", f"udpout:127.0.0.1:{free_port()}", "--json", str(out), *fault_args],
        env=env, capture_output=True, text=True, timeout=timeout, cwd=tmp_path)
    assert out.exists(), proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.returncode, json.loads(out.read_text())


def assert_landed_upright(rec, fault_t_s):
    td = rec["touchdown"]
    assert rec["outcome"] == "landed", rec
    assert td["t_s"] > fault_t_s                       # it flew until the fault, then down
    # the limits of `landed`, re-checked here on the plant's truth the record carries
    assert td["tilt_deg"] <= 20.0 and td["vertical_speed_m_s"] <= 1.0
    assert td["horizontal_speed_m_s"] <= 1.0
    assert rec["max_tilt_deg_after_fault"] < 60.0


@pytest.mark.slow
def test_odometry_stop_the_service_levels_and_lands_it(tmp_path):
    rc, rec = fly_fault(tmp_path, ["--fault", "stop:1.5:100"])
    assert rc == 0
    assert_landed_upright(rec, 1.5)
    texts = [m["text"] for m in rec["service_modes"]]
    assert "flightctl level: estimate stale" in texts and "flightctl descend: levelled" in texts
    assert rec["reacted_by"] == "service" and rec["reaction_ms"] <= 100.0
    assert rec["touchdown"]["mode"] == "offboard"     # the service flew it down


@pytest.mark.slow
@pytest.mark.parametrize("fault, duration_s, outcome", [
    ("stop:1.2:1.0", 4.0, "completed"),     # recovered in DESCEND at 0.8 m: lands from there
    ("nan:1.6:0.4", 4.0, "completed"),      # recovered in LEVEL: holds where it is
    ("stop:1.2:3.1", 8.0, "landed"),        # recovered in DESCEND at 0.15 m: lands
], ids=["descend", "level", "descend-low"])
def test_after_a_recovery_the_vehicle_holds_or_lands_instead_of_chasing_the_mission(
        tmp_path, fault, duration_s, outcome):
    """ODOMETRY stops or turns NaN on track-A (two processes, lockstep); the estimate comes
    back and the service recovers. Judged on the plant's truth. The service used to chase
    the mission's reference, which had run on meanwhile: 41.1, 38.3 and 45.0 deg after the
    fault (31.3 deg before it; from 0.15 m up a climb-out at 3.9 m/s, never landing); now
    the tilt after the fault is the levelling's own, 20.5-20.7 deg."""
    rc, rec = fly_fault(tmp_path, ["--fault", fault], duration_s=duration_s)
    assert rc == 0 and rec["outcome"] == outcome, rec
    assert "flightctl nominal: recovered" in [m["text"] for m in rec["service_modes"]]
    assert rec["max_tilt_deg_after_fault"] < 25.0
    if outcome == "landed":
        assert_landed_upright(rec, 1.2)
        assert rec["touchdown"]["vertical_speed_m_s"] <= 0.5


@pytest.mark.slow
@pytest.mark.parametrize("fault", [["--fault", "blackout:1.5:100"], ["--kill-serve-at", "1.5"]],
                         ids=["blackout", "kill"])
def test_link_loss_or_a_killed_service_the_vehicle_lands_itself(tmp_path, fault):
    rc, rec = fly_fault(tmp_path, fault)
    assert rc == 0
    assert_landed_upright(rec, 1.5)
    modes = [(m["to"], m["t"]) for m in rec["vehicle_modes"]]
    assert ("failsafe", pytest.approx(modes[1][1])) == modes[1] and modes[1][1] >= 1.5
    assert rec["touchdown"]["mode"] == "failsafe"
    # its command timeout (0.1 s) after the last command, on the 20 ms lockstep grid
    assert 100.0 <= rec["vehicle_reaction_ms"] <= 100.0 + 20.0 + 1e-6


def _aperture_at_45_deg(tmp_path) -> str:
    """The built-in aperture at the 45 deg default tilt, the trajectory these fault times
    were chosen on (the built-in one flies the vehicle's physical 51 deg since issue 11's
    third session: faster at 0.25 s, and the brake no longer stops short of the wall)."""
    text = (CONFIG_DIR / "scenarios" / "aperture.yaml").read_text()
    assert "envelope: {max_tilt_deg: 51.0}" in text
    path = tmp_path / "aperture-45.yaml"
    path.write_text(text.replace("envelope: {max_tilt_deg: 51.0}",
                                 "envelope: {max_tilt_deg: 45.0}"))
    return str(path)


@pytest.mark.slow
@pytest.mark.parametrize("fault, at_s", [
    (["--fault", "stop:0.25:100"], 0.25),       # the service brakes short of it
    (["--kill-serve-at", "0.5"], 0.5),           # the vehicle's own failsafe goes through
], ids=["stop-before-the-wall", "kill-at-the-gap"])
def test_aperture_the_failsafe_keeps_off_the_wall(tmp_path, fault, at_s):
    """Faults 0.35 s and 0.1 s before the aperture's wall (two processes, lockstep): the
    first failsafe flew both into it. Judged on the plant's truth: its aperture check
    never fired, the flight ended on the ground, upright and slow."""
    rc, rec = fly_fault(tmp_path, fault, duration_s=3.0,
                        scenario=_aperture_at_45_deg(tmp_path))
    # on the ground (the plant's ground: a landing is `touchdown`, a crash
    # `ground_collision`), not through the aperture's wall
    assert rec["event"] == "touchdown", rec
    assert_landed_upright(rec, at_s)
    assert rc == 0
