"""The estimator in the service, two real processes (`flightctl sitl --lockstep --with-serve
--estimate`), at the five track-A points of track_a_points.py and a payload change, with
and without the SITL's odometry noise. Lockstep (one plant step per command): a loaded
machine cannot starve these flights, so the figures are the estimator's, not the load's;
latency is not modelled in lockstep (real-time runs: README).

The estimate is read from the service's cycle log (`p_hat`, `p_std`, `estimation_ms`) and
judged against the plant's true p (known here: p_c + dp from --dp-at).

Run:  nice -n 19 python docs/results/estimation/sitl_points.py   (sitl_points.md/.jsonl)
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
sys.path.insert(0, str(REPO))

from flightctl.scenario import load_scenario  # noqa: E402
from sitl.closed_loop import convergence_times  # noqa: E402

sys.path.insert(0, str(HERE))
from track_a_points import CHANGE, CHANGE_AT_S, POINTS  # noqa: E402

NOISE = ("0.002", "0.01", "0.001", "0.01")
TIMEOUT_S = 300
NOMINAL = np.array(load_scenario("track-A").vehicle.nominal_params)


def flight(dp, dp_at, noise, port, duration):
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "serve.jsonl"
        cmd = [sys.executable, "-m", "flightctl.cli", "sitl", "--lockstep", "--with-serve",
               "--estimate", "--dp", *map(str, dp), "--dp-at", str(dp_at), "--duration",
               str(duration), "--connect", f"udpout:127.0.0.1:{port}", "--serve-log",
               str(log), "--serve-config", str(REPO / "config" / "flightctl.yaml")]
        if noise:
            cmd += ["--noise", *NOISE]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, env=dict(os.environ, PYTHONPATH=str(REPO)),
                                start_new_session=True)
        try:
            stdout, _ = proc.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)     # sitl and the serve it started
            proc.communicate()
            return {"dp": list(dp), "dp_at": dp_at, "noise": noise, "rc": None,
                    "outcome": f"timed out after {TIMEOUT_S} s", "load": os.getloadavg()[0]}
        run = subprocess.CompletedProcess(cmd, proc.returncode, stdout)
        rows = [json.loads(line) for line in log.read_text().splitlines()
                if line.startswith('{"k"')]
    est = [r for r in rows if r.get("p_hat") is not None]
    t = np.array([r["flight_t_s"] for r in est])
    p_hat = np.array([r["p_hat"] for r in est])
    # the estimate at t is learned from the interval before t (as sim's record)
    p_true = NOMINAL + np.array(dp)[None] * (np.maximum(t - 0.02, 0) >= dp_at)[:, None]
    conv = convergence_times(t, p_hat - p_true, p_true)
    ms = [r["estimation_ms"] for r in est]
    outcome = next((line for line in run.stdout.splitlines() if "outcome" in line), "")
    return {"dp": list(dp), "dp_at": dp_at, "noise": noise, "rc": run.returncode,
            "outcome": outcome.strip(), "final_error": (p_hat[-1] - p_true[-1]).tolist(),
            "final_std": est[-1]["p_std"], **conv,
            "estimation_ms_median": float(np.median(ms)),
            "estimation_ms_p99": float(np.percentile(ms, 99)), "load": os.getloadavg()[0]}


def _s(value) -> str:
    return "never" if value is None else f"{value:.2f}"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def main():
    path = HERE / "sitl_points.jsonl"          # one line per flight, resumable
    out = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    done = {(tuple(r["dp"]), r["dp_at"], r["noise"]) for r in out}
    plan = [(dp, 0.0, noise, 3.0) for noise in (False, True) for dp in POINTS]
    plan += [(CHANGE, CHANGE_AT_S, noise, CHANGE_AT_S + 2.0) for noise in (False, True)]
    with open(path, "a") as fh:
        for dp, at, noise, duration in plan:
            if (tuple(dp), at, noise) in done:
                continue
            out.append(flight(dp, at, noise, free_port(), duration))
            fh.write(json.dumps(out[-1]) + "\n")
            fh.flush()
            print(out[-1], flush=True)
    lines = ["# The estimator in the service, SITL lockstep (two processes)", "",
             "`nice -n 19 python docs/results/estimation/sitl_points.py`; noise "
             f"{' '.join(NOISE)} (POS m, VEL m/s, QUAT, RATE rad/s) where marked; "
             f"load {min(r['load'] for r in out):.1f}-{max(r['load'] for r in out):.1f}.", "",
             "| dp (gx, gy, gz, mp) | change at | noise | outcome | converged s | "
             "re-converged s | final error gx, gy mm; mp g | estimation ms median/p99 |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in out:
        if r["rc"] is None:
            lines.append(f"| {r['dp']} | {r['dp_at'] or '-'} | {'yes' if r['noise'] else 'no'}"
                         f" | {r['outcome']} | | | | |")
            continue
        e = r["final_error"]
        lines.append(
            f"| {r['dp']} | {r['dp_at'] or '-'} | {'yes' if r['noise'] else 'no'} | "
            f"{r['outcome'].replace('outcome: ', '')} | {_s(r['t_converged_s'])} | "
            f"{_s(r['t_reconverged_s']) if r['dp_at'] else '-'} | "
            f"{1e3 * e[0]:+.2f}, {1e3 * e[1]:+.2f}; {1e3 * e[3]:+.1f} | "
            f"{r['estimation_ms_median']:.3f}/{r['estimation_ms_p99']:.3f} |")
    (HERE / "sitl_points.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
