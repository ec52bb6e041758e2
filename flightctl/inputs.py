"""Checks of command-line inputs made before anything flies, each failing with one line
that names the option and what was expected (`ConfigError`, exit 2 in `flightctl.cli`).
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from flightctl.config import ConfigError, VehicleConfig


def output_file(path: str | None, option: str) -> None:
    """`path` can be created or overwritten as a file: its folder exists and is writable,
    and it is not a folder itself. None or "" passes (no output), and so does "-" (standard
    output, `--json -`)."""
    if not path or path == "-":
        return
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{option} {path}: is a directory, expected a file path")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"{option} {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ConfigError(f"{option} {path}: not writable")


def output_dir(path: str, option: str) -> None:
    """`path` is a folder we can write in, or can be created as one."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{option} {path}: is a file, expected a directory")
    existing = p
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {path}: {existing} is not a writable directory")


def parameter_deviation(dp, vehicle: VehicleConfig, option: str = "--dp") -> None:
    """dp = (gx, gy, gz, mp): finite, the CoM offset within the vehicle's 1 m bound and
    the payload mass (nominal + mp) within [0, 20] kg, as `VehicleConfig` allows."""
    if dp is None:
        return
    if not all(math.isfinite(v) for v in dp):
        raise ConfigError(f"{option}: expected four finite numbers (m, m, m, kg), got "
                          f"{list(dp)}")
    com = [c + d for c, d in zip(vehicle.com_offset_m, dp[:3], strict=True)]
    if any(abs(c) > 1.0 for c in com):
        raise ConfigError(f"{option}: CoM offset {com} m outside [-1, 1] m per axis")
    mass = vehicle.payload_mass_kg + dp[3]
    if not 0.0 <= mass <= 20.0:
        raise ConfigError(f"{option}: MP {dp[3]:g} kg gives payload mass {mass:g} kg, "
                          f"expected [0, 20] kg (nominal {vehicle.payload_mass_kg:g} kg)")


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           integer: bool = False):
    """An argparse `type`: a finite number in [lo, hi] (or (lo, hi] with lo_open)."""
    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if integer else 'a number'}, got {text!r}") from None
        ok = math.isfinite(value)
        ok = ok and (lo is None or (value > lo if lo_open else value >= lo))
        ok = ok and (hi is None or value <= hi)
        if not ok and lo is None and hi is None:
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if not ok:
            left = "(" if lo_open else "["
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if integer else 'a number'} in {left}"
                f"{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}], got {text!r}")
        return value
    return parse
