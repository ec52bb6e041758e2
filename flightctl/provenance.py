"""Where an output came from: the code's version and commit, the libraries, the settings.

Every JSON record, CSV summary, cycle log and rerun recording that flightctl writes carries
`provenance(settings)`, so a figure found on a disk months later says which code, which
library versions and which fully resolved settings produced it.
"""

from __future__ import annotations

import dataclasses
import datetime
import functools
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

from flightctl._version import __version__

DEPENDENCIES = ("numpy", "scipy", "casadi", "proxsuite", "pymavlink", "rerun-sdk", "pyyaml")


def plain(value):
    """JSON-able form of configs and scenarios (dataclasses, arrays, tuples, enums)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "value") and hasattr(type(value), "__members__"):  # an Enum
        return value.value
    return value


@functools.cache
def code_version() -> dict:
    """The package version, and the git commit (with a dirty flag for flightctl/, sitl/ and
    hw_interface/) when the code runs from a checkout; commit None for an installed wheel."""
    root = Path(__file__).resolve().parents[1]
    commit, dirty = None, None
    if (root / ".git").exists():
        try:
            commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root,
                                    capture_output=True, text=True,
                                    timeout=10).stdout.strip() or None
            status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no",
                                     "flightctl", "sitl", "hw_interface"], cwd=root,
                                    capture_output=True, text=True, timeout=10).stdout
            dirty = bool(status.strip()) if commit else None
        except (OSError, subprocess.SubprocessError):
            pass
    return {"version": __version__, "commit": commit, "dirty": dirty}


@functools.cache
def dependency_versions() -> dict:
    """Installed versions of the libraries whose behaviour the results depend on."""
    out = {"python": platform.python_version()}
    for name in DEPENDENCIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def provenance(settings: dict | None = None) -> dict:
    """The provenance record: code version, commit, library versions, machine, the command
    line and `settings` (the fully resolved configuration, made JSON-able)."""
    return {
        "flightctl": code_version(),
        "dependencies": dependency_versions(),
        "machine": platform.machine(),
        "created_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command": " ".join(sys.argv),
        "settings": plain(settings) if settings is not None else None,
    }


def scenario_settings(scenario, **extra) -> dict:
    """Resolved settings of a flight: the scenario with its vehicle and controller config
    (after overrides), plus `extra` (controller kind, dp, ...)."""
    return {"scenario": plain(scenario), **{k: plain(v) for k, v in extra.items()}}


def one_line(prov: dict | None = None) -> str:
    """`flightctl 0.1.0 (commit abc1234, dirty)`: for CSV comments and recordings' titles."""
    v = (prov or {"flightctl": code_version()})["flightctl"]
    commit = v.get("commit")
    where = f" (commit {commit[:12]}{', dirty' if v.get('dirty') else ''})" if commit else ""
    return f"flightctl {v['version']}{where}"
