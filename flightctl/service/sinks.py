"""Where the per-cycle records go: the cycle log (JSON lines) and, handed in from outside,
a rerun logger. A sink has `cycle(rec, x, u_model, controller)`, `summary(dict)` and
`close()`; the service calls them in that order and knows nothing else about them.
"""

from __future__ import annotations

import json
import os

import numpy as np

from flightctl.service.stats import CycleRecord


class CycleLogSink:
    """Per-cycle JSON lines at `path`, a summary line on each report. Each file starts with
    `{"provenance": header}` when a header is given (what wrote this log; replay skips it).

    Rotates by size: when the file passes `max_bytes` it becomes `path.1` (the older ones
    `path.2` .. `path.<backups>`, the oldest deleted) and a new `path` is started, so the
    log never takes more than about (backups + 1) x max_bytes. `max_bytes` 0: no rotation.
    """

    def __init__(self, path: str, header: dict | None = None, log_prediction: bool = False,
                 max_bytes: int = 0, backups: int = 0):
        self.path = path
        self.max_bytes = max_bytes
        self.backups = backups
        self.rotations = 0
        self.log_prediction = log_prediction
        self._header = header
        self._open()

    def _open(self) -> None:
        self._fh = open(self.path, "w")
        self._bytes = 0
        if self._header is not None:
            self._write(json.dumps({"provenance": self._header}, default=str) + "\n",
                        rotate=False)

    def _write(self, line: str, rotate: bool = True) -> None:
        self._fh.write(line)
        # counted, not asked: a text file's tell() took ~150 us (more than the record);
        # json.dumps writes ASCII only, so characters are bytes
        self._bytes += len(line)
        if rotate and self.max_bytes and self._bytes >= self.max_bytes:
            self._rotate()

    def _rotate(self) -> None:
        self._fh.close()
        for i in range(self.backups - 1, 0, -1):
            older = f"{self.path}.{i}"
            if os.path.exists(older):
                os.replace(older, f"{self.path}.{i + 1}")
        if self.backups:
            os.replace(self.path, f"{self.path}.1")
        self._open()
        self.rotations += 1

    def cycle(self, rec: CycleRecord, x, u_model, controller) -> None:
        if self.log_prediction and rec.flight_t_s is not None:
            # what the live viewer draws, so that `flightctl replay` can draw it too
            p = controller.prediction
            rec.prediction = {"x": np.asarray(x).tolist(), "u": np.asarray(u_model).tolist(),
                              "x_pred": p.x.tolist(), "u_pred": p.u.tolist(),
                              "rho_u": p.rho_u.tolist(),
                              "position_tube": p.position_tube.tolist()}
        self._write(rec.to_json() + "\n")

    def summary(self, report: dict) -> None:
        self._write(json.dumps(report, default=str) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


class RerunSink:
    """Adapts a `flightctl.viz.logger.TubeLogger` (built by the caller) to the service:
    cycles where the controller ran are enqueued (the logging thread does the rest)."""

    def __init__(self, logger):
        self.logger = logger

    def cycle(self, rec: CycleRecord, x, u_model, controller) -> None:
        if rec.flight_t_s is not None:
            self.logger.log_cycle(rec.flight_t_s, x, u_model, controller,
                                  cycle_ms=rec.work_ms, mode=rec.mode)

    def summary(self, report: dict) -> None:
        pass

    def close(self) -> None:
        self.logger.close()
