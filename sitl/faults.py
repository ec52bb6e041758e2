"""`flightctl faults`: the two-process SITL flown once per fault kind and fault time.

Each run is `flightctl sitl --with-serve` on loopback (real time, or `--lockstep`: one
plant step per command, so a loaded machine changes the wall time but not the flight)
with one fault that lasts for the rest of the flight (`stop`, `freeze`, `attitude-stop`,
`blackout`) or a SIGKILL of the service (`kill`), judged from the plant's true state
(`sitl --json`). Runs go one at a time (two processes each); finished runs are kept in
DIR/runs/ and not flown again, so the same command resumes. DIR/runs.csv has one row per
run, DIR/summary.md/.csv one row per fault kind: landed / crashed / timeout / completed %,
reaction median and max, touchdown speeds median and max, the largest tilt after the fault.
A flight that ends before its fault (a machine starved so long that the lockstep vehicle
stepped on alone, or a scenario the controller fails without a fault) says nothing about
the failsafe: it is flown again (`REFLIGHTS`), and if it still ends early it is counted as
"not judged" and left out of the percentages.

A killed run takes its flight with it: the flight's processes get SIGTERM when this process
ends, however it ends (`sitl.lifetime`), and SIGTERM or Ctrl-C here ends the flight's process
group first. Nothing of an unfinished flight is recorded; the same command flies it again.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightctl.config import ConfigError
from sitl.lifetime import die_with_parent

log = logging.getLogger("flightctl.faults")

FAULTS = ("stop", "freeze", "attitude-stop", "blackout", "kill")
PERMANENT_S = 1000.0
"""Duration of a `--fault` that lasts for the rest of the flight."""
RUN_TIMEOUT_S = 180.0
END_GRACE_S = 3.0
"""A run being ended gets this long after SIGTERM before SIGKILL."""


@dataclass(frozen=True)
class FaultRun:
    kind: str
    at_s: float

    @property
    def name(self) -> str:
        return f"{self.kind}-{self.at_s:g}"


def parse_list(text: str, what: str, allowed: tuple[str, ...] | None = None) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ConfigError(f"--{what}: expected a comma-separated list")
    if allowed is not None:
        bad = [t for t in items if t not in allowed]
        if bad:
            raise ConfigError(f"--{what}: {', '.join(bad)} not one of {', '.join(allowed)}")
    return items


def parse_times(text: str) -> list[float]:
    try:
        times = [float(t) for t in parse_list(text, "times")]
    except ValueError:
        raise ConfigError(f"--times: expected numbers (flight seconds), got {text!r}") from None
    if any(not (0.0 <= t < 1e4) for t in times):
        raise ConfigError(f"--times: expected flight times in [0, 10000) s, got {text!r}")
    return times


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sitl_command(run: FaultRun, scenario: str, controller: str, dp, out_json: Path,
                 serve_config: str, serve_log: Path | None = None,
                 lockstep: bool = False) -> list[str]:
    cmd = [sys.executable, "-m", "flightctl.cli", "sitl", "--scenario", scenario,
           "--with-serve", "--serve-controller", controller, "--serve-config", serve_config,
           "--connect", f"udpout:127.0.0.1:{free_port()}", "--json", str(out_json)]
    if dp is not None:
        cmd += ["--dp", *(f"{v:g}" for v in dp)]
    if run.kind == "kill":
        cmd += ["--kill-serve-at", f"{run.at_s:g}"]
    else:
        cmd += ["--fault", f"{run.kind}:{run.at_s:g}:{PERMANENT_S:g}"]
    if serve_log is not None:
        cmd += ["--serve-log", str(serve_log)]
    if lockstep:
        cmd += ["--lockstep"]
    return cmd


REFLIGHTS = 2
"""A flight that ended before its fault is flown again up to this many times."""


def before_fault(record: dict) -> bool:
    """The flight ended before its fault began (a starved machine, or a scenario the
    nominal controller fails): it says nothing about the failsafe."""
    return not record.get("fault_windows") and record.get("outcome") in (
        "crashed", "landed")


def fly(run: FaultRun, out_dir: Path, scenario: str, controller: str, dp,
        serve_config: str, lockstep: bool = False) -> dict:
    """One run (its kept record if there is one), flown again up to `REFLIGHTS` times
    while it ends before its fault."""
    path = out_dir / "runs" / f"{run.name}.json"
    record = json.loads(path.read_text()) if path.exists() else None
    attempts = 0 if record is None else record["run"].get("attempts", 1)
    while record is None or (before_fault(record) and attempts <= REFLIGHTS):
        if record is not None:
            log.warning("%s ended at %.2f s (%s), before its fault: flown again", run.name,
                        record.get("flight_time_s") or 0.0, record.get("event"))
        new = _fly_once(run, out_dir, scenario, controller, dp, serve_config, lockstep)
        if new is None:
            return record
        attempts += 1
        new["run"]["attempts"] = attempts
        path.write_text(json.dumps(new, indent=1))
        record = new
    return record


def _fly_once(run: FaultRun, out_dir: Path, scenario: str, controller: str, dp,
              serve_config: str, lockstep: bool = False) -> dict | None:
    runs_dir = out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    path = runs_dir / f"{run.name}.json"
    cmd = sitl_command(run, scenario, controller, dp, path.with_suffix(".tmp"), serve_config,
                       lockstep=lockstep)
    t0 = time.monotonic()
    # its own session, so that a run that hangs is ended with the service it started
    # and it ends when this process ends, however (`sitl.lifetime`): a killed `faults` run
    # once left its lockstep vehicle running alone for 1 h 50 min
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=die_with_parent(signal.SIGTERM))
    try:
        out, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        log.warning("%s: no outcome within %.0f s (wall); not recorded, the same command "
                    "flies it again", run.name, RUN_TIMEOUT_S)
        return None
    except BaseException:                 # Ctrl-C, SIGTERM (see main_from_args): its group too
        end_group(proc)
        raise
    tmp = path.with_suffix(".tmp")
    if not tmp.exists():
        raise RuntimeError(f"{run.name}: sitl wrote no outcome (exit {proc.returncode}):\n"
                           f"{out[-2000:]}\n{err[-2000:]}")
    record = json.loads(tmp.read_text())
    record["run"] = {"kind": run.kind, "at_s": run.at_s, "wall_s": time.monotonic() - t0,
                     "command": " ".join(cmd[2:])}
    tmp.unlink()
    return record


def end_group(proc: subprocess.Popen, grace_s: float = END_GRACE_S) -> None:
    """SIGTERM to the run's process group (the vehicle and its service), SIGKILL after
    `grace_s`."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=grace_s)
            return
        except subprocess.TimeoutExpired:
            continue


ROW_FIELDS = ("kind", "at_s", "outcome", "judged", "reaction_ms", "reacted_by",
              "vehicle_reaction_ms", "touchdown_t_s", "touchdown_vertical_m_s",
              "touchdown_horizontal_m_s", "touchdown_tilt_deg", "max_tilt_deg_after_fault",
              "service_modes")


def row(record: dict) -> dict:
    td = record.get("touchdown") or {}
    return {"kind": record["run"]["kind"], "at_s": record["run"]["at_s"],
            "outcome": record["outcome"], "judged": not before_fault(record),
            "reaction_ms": record.get("reaction_ms"),
            "reacted_by": record.get("reacted_by"),
            "vehicle_reaction_ms": record.get("vehicle_reaction_ms"),
            "touchdown_t_s": td.get("t_s"), "touchdown_vertical_m_s": td.get("vertical_speed_m_s"),
            "touchdown_horizontal_m_s": td.get("horizontal_speed_m_s"),
            "touchdown_tilt_deg": td.get("tilt_deg"),
            "max_tilt_deg_after_fault": record.get("max_tilt_deg_after_fault"),
            "service_modes": " > ".join(m["text"].split(":")[0].removeprefix("flightctl ")
                                        for m in record.get("service_modes", []))}


def _stats(values) -> tuple[float | None, float | None]:
    v = [x for x in values if x is not None]
    return (float(np.median(v)), float(np.max(v))) if v else (None, None)


SUMMARY_FIELDS = ("fault", "runs", "not_judged", "landed_pct", "crashed_pct", "timeout_pct",
                  "completed_pct", "reaction_median_ms", "reaction_max_ms",
                  "vertical_median_m_s", "vertical_max_m_s", "horizontal_median_m_s",
                  "horizontal_max_m_s", "tilt_max_deg")


def summarise(rows: list[dict], kinds: list[str]) -> list[dict]:
    out = []
    for kind in kinds:
        every = [r for r in rows if r["kind"] == kind]
        rs = [r for r in every if r.get("judged", True)]   # the rest ended before the fault
        if not rs:
            continue
        n = len(rs)
        pct = {o: 100.0 * sum(r["outcome"] == o for r in rs) / n
               for o in ("landed", "crashed", "timeout", "completed")}
        react = _stats(r["reaction_ms"] for r in rs)
        vert = _stats(r["touchdown_vertical_m_s"] for r in rs)
        horiz = _stats(r["touchdown_horizontal_m_s"] for r in rs)
        out.append({"fault": kind, "runs": n, "not_judged": len(every) - n,
                    "landed_pct": pct["landed"],
                    "crashed_pct": pct["crashed"], "timeout_pct": pct["timeout"],
                    "completed_pct": pct["completed"], "reaction_median_ms": react[0],
                    "reaction_max_ms": react[1], "vertical_median_m_s": vert[0],
                    "vertical_max_m_s": vert[1], "horizontal_median_m_s": horiz[0],
                    "horizontal_max_m_s": horiz[1],
                    "tilt_max_deg": _stats(r["max_tilt_deg_after_fault"] for r in rs)[1]})
    return out


def _fmt(v) -> str:
    if v is None:
        return "-"
    return f"{v:.0f}" if isinstance(v, float) and abs(v) >= 10 else (
        f"{v:.2f}" if isinstance(v, float) else str(v))


def write_tables(out_dir: Path, rows: list[dict], summary: list[dict], header: str) -> None:
    with open(out_dir / "runs.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, ROW_FIELDS)
        w.writeheader()
        w.writerows(rows)
    with open(out_dir / "summary.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, SUMMARY_FIELDS)
        w.writeheader()
        w.writerows(summary)
    lines = [header, "",
             "| fault | runs | not judged | landed % | crashed % | timeout % | completed % | "
             "reaction median / max ms | touchdown down median / max m/s | across median / "
             "max m/s | tilt max deg |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for s in summary:
        lines.append(
            f"| {s['fault']} | {s['runs']} | {s['not_judged']} | {s['landed_pct']:.0f} | "
            f"{s['crashed_pct']:.0f}"
            f" | {s['timeout_pct']:.0f} | {s['completed_pct']:.0f} | "
            f"{_fmt(s['reaction_median_ms'])} / {_fmt(s['reaction_max_ms'])} | "
            f"{_fmt(s['vertical_median_m_s'])} / {_fmt(s['vertical_max_m_s'])} | "
            f"{_fmt(s['horizontal_median_m_s'])} / {_fmt(s['horizontal_max_m_s'])} | "
            f"{_fmt(s['tilt_max_deg'])} |")
    (out_dir / "summary.md").write_text("\n".join(lines) + "\n")


def _terminated(signum, frame):
    raise SystemExit(128 + signum)


def main_from_args(args) -> int:
    # SIGTERM unwinds like Ctrl-C, so that the flight under way is ended with its group
    signal.signal(signal.SIGTERM, _terminated)
    kinds = parse_list(args.faults, "faults", FAULTS)
    times = parse_times(args.times)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = [FaultRun(k, t) for k in kinds for t in times]
    rows = []
    header = (f"# Faults: {args.scenario}, {args.controller}, dp = "
              f"{' '.join(f'{v:g}' for v in args.dp) if args.dp else 'nominal'}\n\n"
              f"`flightctl faults --scenario {args.scenario} --controller {args.controller} "
              f"--faults {args.faults} --times {args.times}"
              f"{' --dp ' + ' '.join(f'{v:g}' for v in args.dp) if args.dp else ''}"
              f"{' --lockstep' if args.lockstep else ''} --out {args.out}`; each fault "
              f"lasts for the rest of the flight. Reaction: "
              f"from the last valid odometry before the fault to the first failsafe command "
              f"on the wire (the service's, or the vehicle's own when it acts first), in "
              f"flight (plant) time.")
    for i, run in enumerate(runs):
        record = fly(run, out_dir, args.scenario, args.controller, args.dp, args.serve_config,
                     args.lockstep)
        if record is None:
            continue
        rows.append(row(record))
        r = rows[-1]
        print(f"[{i + 1}/{len(runs)}] {run.name}: {r['outcome']} reaction "
              f"{_fmt(r['reaction_ms'])} ms by {r['reacted_by']}, touchdown "
              f"{_fmt(r['touchdown_vertical_m_s'])} / {_fmt(r['touchdown_horizontal_m_s'])} "
              f"m/s, tilt {_fmt(r['touchdown_tilt_deg'])}", flush=True)
        write_tables(out_dir, rows, summarise(rows, kinds), header)
    summary = summarise(rows, kinds)
    write_tables(out_dir, rows, summary, header)
    print((out_dir / "summary.md").read_text())
    return 0
