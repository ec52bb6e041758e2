"""Where the per-cycle records go: the cycle log (JSON lines) and, handed in from outside,
a rerun logger. A sink has `cycle(rec, x, u_model, controller)`, `summary(dict)` and
`close()`; the service calls them in that order and knows nothing else about them.
"""

from __future__ import annotations

import json

import numpy as np

from flightctl.service.stats import CycleRecord


class CycleLogSink:
    """Per-cycle JSON lines at `path`, a summary line on each report. The first line is
    `{"provenance": header}` when a header is given (what wrote this log; replay skips it)."""

    def __init__(self, path: str, header: dict | None = None, log_prediction: bool = False):
        self._fh = open(path, "w")
        self.log_prediction = log_prediction
        if header is not None:
            self._fh.write(json.dumps({"provenance": header}, default=str) + "\n")

    def cycle(self, rec: CycleRecord, x, u_model, controller) -> None:
        if self.log_prediction and rec.flight_t_s is not None:
            # what the live viewer draws, so that `flightctl replay` can draw it too
            p = controller.prediction
            rec.prediction = {"x": np.asarray(x).tolist(), "u": np.asarray(u_model).tolist(),
                              "x_pred": p.x.tolist(), "u_pred": p.u.tolist(),
                              "rho_u": p.rho_u.tolist(),
                              "position_tube": p.position_tube.tolist()}
        self._fh.write(rec.to_json() + "\n")

    def summary(self, report: dict) -> None:
        self._fh.write(json.dumps(report, default=str) + "\n")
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
