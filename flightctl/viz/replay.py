"""`flightctl replay FILE.jsonl --rerun ...`: a service cycle log as a rerun recording.

Accepted format: one JSON object per line. Lines with a ``summary`` key (the service's
summaries) and lines that are not objects are skipped; so are cycles in which the
controller did not run (``flight_t_s`` null). Per cycle, every field is optional except
the time:

===================  ==========================  ========================================
field                written by                  shown as
===================  ==========================  ========================================
flight_t_s           `flightctl serve`           timeline ``time`` (s); else ``t_s``
position (3)         `flightctl serve`           drone position, path, position error
command_rad_s (4)    `flightctl serve`           rotor commands (u = w^2 / input scale)
qp_iterations        `flightctl serve`           QP iterations
qp_status, mode      `flightctl serve`           status text log
rho_u_max            `flightctl serve`           tube radius (max over rotors and stages)
feedback_ms, preparation_ms, gains_ms, tubes_ms, work_ms   cycle ms
x (13)               `Frame.to_record()`         pose with attitude (q wxyz), overrides
                                                 position
u (4)                `Frame.to_record()`         rotor commands in model units, overrides
                                                 command_rad_s
x_pred (N+1, 13)     `Frame.to_record()`         predicted trajectory
u_pred (N, 4)        `Frame.to_record()`         (kept, not drawn)
rho_u (N, 4)         `Frame.to_record()`         tightened bounds and tube radius per rotor
position_tube (N+1, 3, 3)  `Frame.to_record()`   tube ellipsoids
===================  ==========================  ========================================

`flightctl serve --log-prediction` (config `log_prediction: true`) writes x, u, x_pred,
u_pred, rho_u and position_tube under a ``prediction`` key: its replay shows the same
layout as the live viewer, tubes and prediction included. Without it the log carries the
largest tube radius only, and the replay shows the path, commands, nominal bounds, errors,
iterations and times, but no prediction, no tube ellipsoids and no tightened bounds. The
first line of a serve log (``provenance``) is skipped.

The reference, the aperture and the nominal input bounds come from the scenario
(``--scenario``, else the ``scenario`` of the service config ``--config``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flightctl.viz.logger import Frame


def _arr(rec: dict, key: str):
    v = rec.get(key)
    return None if v is None else np.asarray(v, dtype=float)


def frame_from_record(rec: dict) -> Frame | None:
    """One log line (already parsed) to a Frame, or None if it is not a flown cycle."""
    if not isinstance(rec, dict) or "summary" in rec:
        return None
    if isinstance(rec.get("prediction"), dict):  # serve's log_prediction
        rec = {**rec, **rec["prediction"]}
    t = rec.get("flight_t_s", rec.get("t_s"))
    if t is None:
        return None
    times = None
    if "feedback_ms" in rec or "preparation_ms" in rec:
        times = tuple(float(rec.get(k) or 0.0) for k in ("feedback_ms", "preparation_ms",
                                                          "gains_ms", "tubes_ms"))
    it = rec.get("qp_iterations")
    return Frame(
        t_s=float(t), x=_arr(rec, "x"), u=_arr(rec, "u"), x_pred=_arr(rec, "x_pred"),
        u_pred=_arr(rec, "u_pred"), rho_u=_arr(rec, "rho_u"),
        position_tube=_arr(rec, "position_tube"), status=rec.get("qp_status"),
        qp_iterations=None if it is None else int(it), times=times,
        cycle_ms=rec.get("work_ms"), mode=rec.get("mode"), position=_arr(rec, "position"),
        command_rad_s=_arr(rec, "command_rad_s"), rho_u_max=rec.get("rho_u_max"))


def log_provenance(path: str | Path) -> dict | None:
    """The provenance header (first line) of a cycle log written by `flightctl serve`."""
    with open(path) as fh:
        first = fh.readline()
    try:
        rec = json.loads(first)
    except json.JSONDecodeError:
        return None
    return rec.get("provenance") if isinstance(rec, dict) else None


def read_frames(path: str | Path):
    """Yield (line number, Frame) for the flown cycles of a JSON-lines log."""
    with open(path) as fh:
        for n, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{n}: not JSON ({exc.msg})") from None
            frame = frame_from_record(rec)
            if frame is not None:
                yield n, frame


def replay(path: str | Path, scenario, sinks, name: str | None = None,
           settings: dict | None = None) -> dict:
    """Write the log at `path` to the sinks; returns counts. Not real time: no queue."""
    from flightctl.viz import layout
    from flightctl.viz.logger import open_recording, parse_sinks

    opened = open_recording(parse_sinks(sinks), name=name or Path(path).stem,
                            blueprint=layout.blueprint(scenario), settings=settings)
    rec = opened.stream
    layout.log_static(rec, scenario)
    writer = layout.FrameWriter(rec, scenario)
    cycles = 0
    try:
        for _, frame in read_frames(path):
            writer.write(frame)
            cycles += 1
        rec.flush(timeout_sec=30.0)
    finally:
        opened.close()
    return {"cycles": cycles}
