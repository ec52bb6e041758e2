"""`flightctl bench --service-overhead S`: what the service adds to the controller.

Two real processes on loopback, as in flight: `flightctl serve` (real time) and
`flightctl sitl` streaming ODOMETRY and ATTITUDE_QUATERNION at 200 Hz. They fly track-A's
closed circuit over and over (`loop_scenario`), so that the controller tracks a moving
reference for the whole time (track-A itself ends after 12 s and the rest would be hover).
From the service's cycle log, per cycle where the controller ran: the cycle's work (poll
to end of preparation), the controller's share (feedback + preparation), their difference
(the service's overhead: receive, decode, gate, failsafe, encode, send, record), its
receive part (poll and handling) and the receive-to-send latency. The controller cycles
are counted against the flight's periods: a flight that ended early (a crash, a
hand-over) is reported as such, not averaged over. Then the timer probe at the same rate
for the same time, so the figures can be read against what the machine's scheduler alone
does.

All figures are wall time: a cycle preempted by another process counts in them (on the
shared two-core VM: other jobs, the sandbox's tool backends, kernel threads; not the SITL,
`perf sched` in docs/results/service-overhead/preemption/perf_sched.txt). Without SCHED_FIFO the
preparation, which follows the send, was preempted in 47-97 % of the cycles and the
controller's median doubled (docs/results/service-overhead/README.md, sixth session);
`config` (`flightctl bench --service-config`) benches another configuration, e.g. with
`realtime.sched_fifo_priority`, and the report says which real-time measures took effect.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from flightctl.bench import timer_probe
from flightctl.config import CONFIG_DIR

CIRCUIT = [[0, 0, 1], [2, 0, 1.6], [2, 2, 1.0], [0, 2, 1.6]]
"""Track-A's closed circuit (config/scenarios/track-A.yaml without its last leg)."""


def loop_scenario(duration_s: float, path: Path) -> Path:
    """Track-A's circuit flown at its 1 m/s for `duration_s` (plus 2 s), as a scenario file
    (the same vehicle and controller as track-A)."""
    lap_m = sum(float(np.linalg.norm(np.subtract(b, a)))
                for a, b in zip(CIRCUIT, CIRCUIT[1:] + CIRCUIT[:1], strict=True))
    laps = int(np.ceil((duration_s + 2.0) / lap_m)) + 1
    path.write_text(yaml.safe_dump({
        "kind": "tracking", "description": f"track-A's circuit, {laps} laps (bench)",
        "vehicle": "iris_sim", "controller": "tracking_sim", "start": CIRCUIT[0],
        "waypoints": CIRCUIT * laps + [CIRCUIT[0]], "speed_m_s": 1.0, "yaw": "constant",
        "duration_s": duration_s + 2.0}))
    return path


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stats(values) -> dict:
    a = np.asarray(values, dtype=float)
    if not a.size:
        return {"median": None, "p99": None, "n": 0}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "n": int(a.size)}


def service_overhead(duration_s: float, config: str | None = None) -> dict:
    """Fly `duration_s` on loopback; the figures described in the module docstring."""
    config = config or str(CONFIG_DIR / "flightctl.yaml")
    cli = [sys.executable, "-m", "flightctl.cli"]
    port = _free_port()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "serve.jsonl"
        scenario = str(loop_scenario(duration_s, Path(tmp) / "circuit.yaml"))
        serve = subprocess.Popen(cli + ["serve", "--config", config, "--arm", "--duration",
                                        str(duration_s), "--scenario", scenario, "--device",
                                        f"udpin:127.0.0.1:{port}", "--log", str(log)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        sitl = subprocess.run(cli + ["sitl", "--scenario", scenario, "--duration",
                                     str(duration_s + 1.0), "--connect",
                                     f"udpout:127.0.0.1:{port}"],
                              capture_output=True, text=True, timeout=duration_s + 120)
        try:
            serve.wait(timeout=60)
        except subprocess.TimeoutExpired:
            # still flying its failsafe after the vehicle ended (a starved flight): SIGTERM
            # lands or hands over, a second one stops it; its summary is written either way
            for _ in range(2):
                serve.terminate()
                try:
                    serve.wait(timeout=30)
                    break
                except subprocess.TimeoutExpired:
                    continue
            else:
                serve.kill()
                serve.wait()
        lines = [json.loads(line) for line in log.read_text().splitlines()]
    cycles = [r for r in lines if "k" in r and r["flight_t_s"] is not None]
    summary = lines[-1]
    work = [r["work_ms"] for r in cycles]
    ctrl = [r["feedback_ms"] + r["preparation_ms"] for r in cycles]
    period_s = summary["summary"]["period_ms"] * 1e-3
    probe = timer_probe(1.0 / period_s, duration_s)
    outcome = next((line.strip() for line in sitl.stdout.splitlines()
                    if line.strip().startswith("outcome:")), "outcome: ?")
    return {
        "duration_s": duration_s, "cycles": len(cycles),
        "cycles_expected": int(round(duration_s / period_s)), "sitl_rc": sitl.returncode,
        "last_flight_t_s": cycles[-1]["flight_t_s"] if cycles else None,
        "sitl_outcome": outcome,
        "modes": summary["summary"]["modes"],
        "cycle_work_ms": _stats(work), "controller_ms": _stats(ctrl),
        "service_overhead_ms": _stats(np.subtract(work, ctrl)),
        "receive_ms": _stats([r["receive_ms"] for r in cycles if "receive_ms" in r]),
        "feedback_ms": _stats([r["feedback_ms"] for r in cycles]),
        "latency_ms": _stats([r["latency_ms"] for r in cycles if r["latency_ms"] is not None]),
        "skipped_periods": summary["extra"]["skipped periods"],
        "qp_over_budget": summary["extra"].get("qp over budget"),
        "odometry_superseded": summary["extra"].get("odometry superseded"),
        "odometry_prechecked": summary["extra"].get("odometry prechecked"),
        "commands_compiled": summary["extra"].get("commands compiled"),
        "commands_python": summary["extra"].get("commands python"),
        "realtime": summary["extra"].get("realtime"), "config": config,
        "timer_probe": probe, "load_average": os.getloadavg(),
    }


def format_overhead(r: dict) -> str:
    def f(s):
        return "-" if s["median"] is None else f"median {s['median']:.3f} p99 {s['p99']:.3f}"
    sleep = r["timer_probe"]["sleep"]
    last = r["last_flight_t_s"]
    short = last is None or last < r["duration_s"] - 1.0
    return "\n".join([
        f"service on loopback, {r['cycles']} controller cycles of {r['cycles_expected']} "
        f"periods in {r['duration_s']:g} s, the last at flight t = "
        f"{'-' if last is None else f'{last:.2f}'} s"
        f"{' (THE FLIGHT ENDED EARLY)' if short else ''} "
        f"(load average {', '.join(f'{v:.2f}' for v in r['load_average'])})",
        f"  vehicle: {r['sitl_outcome']}; cycles per mode {r['modes']}",
        f"  service: {r.get('config')}; real-time measures in effect {r.get('realtime')}",
        f"  cycle work ms:          {f(r['cycle_work_ms'])}",
        f"  controller ms:          {f(r['controller_ms'])}  (feedback + preparation)",
        f"  service overhead ms:    {f(r['service_overhead_ms'])}",
        f"    of which receive ms:  {f(r['receive_ms'])}  (poll, decode, gate, handle)",
        f"  receive-to-send ms:     {f(r['latency_ms'])}",
        f"    of which feedback ms: {f(r['feedback_ms'])}  (the QP)",
        f"  skipped periods: {r['skipped_periods']}; qp over budget: {r['qp_over_budget']}; "
        f"odometry superseded (not decoded): {r['odometry_superseded']}",
        f"  commands built compiled / in Python: {r.get('commands_compiled')} / "
        f"{r.get('commands_python')}",
        f"  timer probe (sleeping loop, no work): lateness median {sleep['median_ms']:.3f} "
        f"p99 {sleep['p99_ms']:.3f} max {sleep['max_ms']:.1f} ms; "
        f"{sleep['over_20pct_period']} of {sleep['samples']} periods late by > 20 %",
    ])
