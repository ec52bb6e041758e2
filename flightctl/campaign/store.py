"""The campaign directory: identity, the append-only run table and per-run time series.

DIR/campaign.json   what the campaign is (scenario, settings, controllers, grid); a re-run
                    with a different identity is refused
DIR/runs.csv        one row per finished run, appended and fsync'ed as each run ends
DIR/series/<controller>_<run>.npz   t, r, u and the deviation norm e of that run
DIR/sessions.jsonl  one line per invocation: command, version, commit, runs, wall time

A series file is written (atomically) before its row, so a row always has its series; a
line cut by a kill is dropped when the table is opened again.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from flightctl.provenance import plain

COLUMNS = ("controller", "run", "index", "gx", "gy", "gz", "mp", "inside", "success",
           "failure_reason", "t_pass", "samples", "rmse_to_reference_m", "rmse_deviation_m",
           "max_deviation_m", "state_cost", "input_cost", "saturated_fraction",
           "solver_failures", "capped_radii", "wall_s", "worker",
           "min_height_m", "max_tilt_deg", "max_speed_m_s", "envelope_violations", "max_slack",
           *(f"{q}_{name}" for q in ("p_hat", "p_std", "p_error", "w_half")
             for name in ("gx", "gy", "gz", "mp")),
           "t_converged_s", "estimator_jumps")
# envelope_violations: "kind:samples;..." of the kinds with samples (flightctl.envelope), or ""
# p_hat/p_std/p_error/w_half_*: the final estimate (m, m, m, kg), its std, its error against
# the plant's true p and the tube ellipsoid's half-widths sqrt(W_ii); t_converged_s: when the
# error settled within sitl.closed_loop.CONVERGENCE_TOL (nan: never, or no estimator)
ENVELOPE_COLUMNS = COLUMNS[COLUMNS.index("min_height_m"):]
ESTIMATION_COLUMNS = COLUMNS[COLUMNS.index("p_hat_gx"):]
LAYOUTS = (COLUMNS, COLUMNS[:-len(ESTIMATION_COLUMNS)],
           COLUMNS[:-len(ENVELOPE_COLUMNS)])   # ENVELOPE_COLUMNS holds the estimation's
"""The table layouts a runs.csv may have: today's, before the estimation columns, before
the envelope columns (older tables are read with the missing columns empty)."""
_INT = {"index", "samples", "solver_failures", "capped_radii"}
_BOOL = {"inside", "success"}
_STR = {"controller", "run", "failure_reason", "worker", "envelope_violations"}


def _blank(name: str):
    """The value of a column a row or an older table does not have."""
    return "" if name in _STR else math.nan


class IdentityMismatch(RuntimeError):
    pass


_plain = plain


def identity(scenario, controllers, grid, overrides: dict, example_dp) -> dict:
    """What makes two invocations the same campaign: the fully resolved scenario (vehicle,
    controller settings after --set, task), the controllers, the grid and the example dp."""
    resolved = _plain(scenario)
    fingerprint = hashlib.sha256(json.dumps(resolved, sort_keys=True).encode()).hexdigest()
    return {
        "scenario": scenario.name,
        "controllers": list(controllers),
        "grid": grid if isinstance(grid, str) else list(grid),
        "set": {k: _plain(v) for k, v in sorted(overrides.items())},
        "param_deviation_max": list(scenario.controller.param_deviation_max),
        "example_dp": list(example_dp),
        "scenario_sha256": fingerprint,
        "resolved_scenario": resolved,
    }


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    return str(value)


def _parse(name: str, text: str):
    if name in _STR:
        return text
    if name in _BOOL:
        return text == "1"
    if name in _INT:
        return int(text)
    return float(text)


class CampaignStore:
    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.runs_path = self.root / "runs.csv"
        self.series_dir = self.root / "series"
        self.identity_path = self.root / "campaign.json"

    # -- identity ---------------------------------------------------------------------------
    def open(self, ident: dict) -> None:
        """Create the directory for `ident`, or check that it holds the same campaign."""
        self.root.mkdir(parents=True, exist_ok=True)
        self.series_dir.mkdir(exist_ok=True)
        if self.identity_path.exists():
            stored = json.loads(self.identity_path.read_text())
            diff = [k for k in sorted(set(stored) | set(ident)) if stored.get(k) != ident.get(k)]
            if diff:
                lines = [f"  {k}: stored {json.dumps(stored.get(k))[:200]}, "
                         f"now {json.dumps(ident.get(k))[:200]}"
                         for k in diff if k != "resolved_scenario"]
                if "resolved_scenario" in diff:
                    lines.append("  resolved_scenario: the scenario, vehicle or controller "
                                 "settings differ (see campaign.json)")
                raise IdentityMismatch(
                    f"{self.root} holds a different campaign; refusing to mix results.\n"
                    + "\n".join(lines)
                    + "\nUse another --out directory, or the stored settings.")
        else:
            tmp = self.identity_path.with_suffix(".tmp")
            tmp.write_text(json.dumps(ident, indent=1, sort_keys=True) + "\n")
            os.replace(tmp, self.identity_path)

    def load_identity(self) -> dict:
        return json.loads(self.identity_path.read_text())

    # -- runs -------------------------------------------------------------------------------
    def rows(self) -> list[dict]:
        """The finished runs; drops (and truncates away) a last line cut by a kill."""
        if not self.runs_path.exists():
            return []
        data = self.runs_path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            with open(self.runs_path, "r+b") as fh:
                fh.truncate(cut)
            data = data[:cut]
        reader = csv.reader(io.StringIO(data.decode()))
        header = next(reader, None)
        if header is None:
            return []
        header = tuple(header)
        # a table from before the envelope or estimation columns: read with them empty
        if header not in LAYOUTS:
            raise IdentityMismatch(f"{self.runs_path}: unexpected columns {list(header)}")
        missing = {k: _blank(k) for k in COLUMNS[len(header):]}
        out, seen = [], set()
        for fields in reader:
            if len(fields) != len(header):
                continue
            row = {k: _parse(k, v) for k, v in zip(header, fields, strict=True)} | missing
            key = (row["controller"], row["run"])
            if key in seen:
                continue
            seen.add(key)
            out.append(row)
        return out

    def append(self, row: dict, series: dict | None = None) -> None:
        columns = COLUMNS
        if self.runs_path.exists() and self.runs_path.stat().st_size:
            with open(self.runs_path) as fh:
                columns = tuple(next(csv.reader(fh)))
            # a table begun before the estimation columns goes on in its own layout (the
            # same campaign, resumed); one from before the envelope columns is refused
            if columns not in LAYOUTS[:2]:
                raise IdentityMismatch(f"{self.runs_path}: written before the envelope "
                                       "columns; use another --out directory")
        if series is not None:
            self.write_series(row["controller"], row["run"], series)
        new = not self.runs_path.exists() or self.runs_path.stat().st_size == 0
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        if new:
            writer.writerow(columns)
        writer.writerow([_fmt(row[k] if k in row else _blank(k)) for k in columns])
        with open(self.runs_path, "a") as fh:
            fh.write(buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())

    # -- series -----------------------------------------------------------------------------
    def series_path(self, controller: str, run: str) -> Path:
        return self.series_dir / f"{controller}_{run}.npz"

    def write_series(self, controller: str, run: str, series: dict) -> None:
        path = self.series_path(controller, run)
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez_compressed(tmp, **{k: np.asarray(v) for k, v in series.items()})
        os.replace(tmp, path)

    def has_series(self, controller: str, run: str) -> bool:
        return self.series_path(controller, run).exists()

    def series(self, controller: str, run: str) -> dict[str, np.ndarray]:
        with np.load(self.series_path(controller, run)) as data:
            return {k: data[k] for k in data.files}

    # -- sessions ---------------------------------------------------------------------------
    def log_session(self, record: dict) -> None:
        with open(self.root / "sessions.jsonl", "a") as fh:
            fh.write(json.dumps(record, sort_keys=True) + "\n")

    def sessions(self) -> list[dict]:
        path = self.root / "sessions.jsonl"
        if not path.exists():
            return []
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
