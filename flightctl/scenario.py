"""Scenarios: a vehicle, controller settings, a start and a task (Sect. IV-B).

A scenario is a YAML file; the built-in names (`track-A`, `aperture`, ...) resolve to
`config/scenarios/<name>.yaml`, where their design is documented. `vehicle` and `controller`
name files of `config/` (or are paths), wherever the scenario file lives.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightctl.config import (
    CONFIG_DIR,
    Box,
    ConfigError,
    ControllerConfig,
    EnvelopeConfig,
    VehicleConfig,
    builtin_names,
    builtin_path,
    from_mapping,
    load_controller,
    load_vehicle,
    load_yaml,
    spec,
)


@dataclass(frozen=True)
class Aperture:
    """The gap of (37): |z - center_z| <= half_height while (x, y) is over the footprint."""

    x_range: tuple[float, ...] = spec(-1e3, 1e3, "m", "footprint x interval", length=2)
    y_range: tuple[float, ...] = spec(-1e3, 1e3, "m", "footprint y interval", length=2)
    center_z: float = spec(-1e3, 1e3, "m", "h_z")
    half_height: float = spec(1e-3, 100, "m", "a_z")

    def over_footprint(self, xy: np.ndarray) -> np.ndarray:
        """Whether each (x, y) row of `xy` (..., 2) lies over the footprint A_fp."""
        xy = np.asarray(xy)
        return ((xy[..., 0] >= self.x_range[0]) & (xy[..., 0] <= self.x_range[1])
                & (xy[..., 1] >= self.y_range[0]) & (xy[..., 1] <= self.y_range[1]))

    def reached_within(self, xy: np.ndarray, v_xy: np.ndarray, lookahead_s: float
                       ) -> np.ndarray:
        """Whether the straight path xy + tau v_xy, 0 <= tau <= lookahead_s, of each row
        (..., 2) touches the footprint (slab test; lookahead 0: `over_footprint`)."""
        xy, v = np.asarray(xy, float), np.asarray(v_xy, float)
        t_in = np.zeros(xy.shape[:-1])
        t_out = np.full(xy.shape[:-1], float(lookahead_s))
        for axis, (lo, hi) in enumerate((self.x_range, self.y_range)):
            p, d = xy[..., axis], v[..., axis]
            still = np.abs(d) < 1e-12
            with np.errstate(divide="ignore", invalid="ignore"):
                t0, t1 = (lo - p) / d, (hi - p) / d
            enter = np.where(still, np.where((p >= lo) & (p <= hi), -np.inf, np.inf),
                             np.minimum(t0, t1))
            leave = np.where(still, np.where((p >= lo) & (p <= hi), np.inf, -np.inf),
                             np.maximum(t0, t1))
            t_in, t_out = np.maximum(t_in, enter), np.minimum(t_out, leave)
        return t_in <= t_out

    def violated(self, r: np.ndarray, tolerance_m: float = 1e-3) -> np.ndarray:
        """Whether positions r (..., 3) violate (37) by more than `tolerance_m`.

        The MPC plans exactly on the bound when it has to; the plant then lands within
        about 1e-8 m of it (finer integrator, RTI residual), so the check allows 1 mm.
        """
        r = np.asarray(r)
        return self.over_footprint(r[..., :2]) & (np.abs(r[..., 2] - self.center_z)
                                                  > self.half_height + tolerance_m)


@dataclass(frozen=True)
class EnvelopeNarrowing:
    """A scenario's `envelope` section: any subset of the vehicle's limits, each only
    narrower (a higher floor, a lower ceiling, smaller tilt and speeds, a geofence inside
    the vehicle's); keep-out boxes add to the vehicle's."""

    floor_z_m: float | None = spec(-1e3, 1e3, "m", default=None)
    floor_margin_m: float | None = spec(0, 10, "m", default=None)
    ceiling_z_m: float | None = spec(-1e3, 1e3, "m", default=None)
    max_tilt_deg: float | None = spec(1, 89, "deg", default=None)
    max_speed_horizontal_m_s: float | None = spec(0.1, 100, "m/s", default=None)
    max_speed_vertical_m_s: float | None = spec(0.1, 100, "m/s", default=None)
    geofence: Box | None = spec(default=None)
    keep_out: tuple[Box, ...] = spec(default=())
    keep_out_margin_m: float | None = spec(0, 10, "m", default=None)


# What a scenario flies when it says nothing about tilt: a cautious operating limit below
# the vehicle's physical one (a scenario that needs more, the paper's aperture, says so).
DEFAULT_MAX_TILT_DEG = 45.0


def narrow_envelope(vehicle: EnvelopeConfig, narrowing: EnvelopeNarrowing | None,
                    where: str) -> EnvelopeConfig:
    """The vehicle's (physical) envelope narrowed by a scenario; widening any limit is an
    error. Without a `max_tilt_deg` the tilt is DEFAULT_MAX_TILT_DEG (or the vehicle's, if
    lower)."""
    narrowing = narrowing or EnvelopeNarrowing()
    changes: dict = {"max_tilt_deg": min(DEFAULT_MAX_TILT_DEG, vehicle.max_tilt_deg)}
    lower_is_narrower = ("max_tilt_deg", "max_speed_horizontal_m_s", "max_speed_vertical_m_s")
    for name in ("floor_z_m", "floor_margin_m", "keep_out_margin_m", *lower_is_narrower):
        value, limit = getattr(narrowing, name), getattr(vehicle, name)
        if value is None:
            continue
        wider = value > limit if name in lower_is_narrower else value < limit
        if wider:
            raise ConfigError(f"{where}envelope.{name}: {value} widens the vehicle's "
                              f"{limit} (a scenario may only narrow the envelope)")
        changes[name] = value
    if narrowing.ceiling_z_m is not None:
        if vehicle.ceiling_z_m is not None and narrowing.ceiling_z_m > vehicle.ceiling_z_m:
            raise ConfigError(f"{where}envelope.ceiling_z_m: {narrowing.ceiling_z_m} widens "
                              f"the vehicle's {vehicle.ceiling_z_m}")
        changes["ceiling_z_m"] = narrowing.ceiling_z_m
    if narrowing.geofence is not None:
        outer = vehicle.geofence
        if outer is not None and (np.any(np.less(narrowing.geofence.lower, outer.lower))
                                  or np.any(np.greater(narrowing.geofence.upper, outer.upper))):
            raise ConfigError(f"{where}envelope.geofence: must lie inside the vehicle's")
        changes["geofence"] = narrowing.geofence
    changes["keep_out"] = vehicle.keep_out + narrowing.keep_out
    try:
        return dataclasses.replace(vehicle, **changes)
    except ConfigError as exc:
        raise ConfigError(f"{where}{exc}") from None


@dataclass(frozen=True)
class ScenarioFile:
    """The YAML schema of a scenario file (paths and names unresolved)."""

    kind: str = spec(choices=("tracking", "aperture"))
    vehicle: str = spec(doc="config/vehicles/<name>.yaml, or a path")
    controller: str = spec(doc="config/controllers/<name>.yaml, or a path")
    start: tuple[float, ...] = spec(-1e3, 1e3, "m", "hover start position", length=3)
    duration_s: float = spec(0.02, 3600, "s")
    description: str = spec(default="", doc="what the scenario is for")
    waypoints: tuple[tuple[float, ...], ...] | None = spec(-1e3, 1e3, "m", default=None)
    speed_m_s: float | None = spec(0.01, 20, "m/s", default=None)
    yaw: str = spec(choices=("constant", "heading"), default="constant")
    goal: tuple[float, ...] | None = spec(-1e3, 1e3, "m", length=3, default=None)
    aperture: Aperture | None = spec(default=None)
    envelope: EnvelopeNarrowing | None = spec(default=None, doc="narrows the vehicle's")


@dataclass(frozen=True)
class Scenario:
    name: str
    kind: str
    vehicle: VehicleConfig
    controller: ControllerConfig
    start: np.ndarray
    duration_s: float
    waypoints: np.ndarray | None = None
    speed_m_s: float | None = None
    yaw: str = "constant"
    goal: np.ndarray | None = None
    aperture: Aperture | None = None
    description: str = ""
    envelope: EnvelopeConfig = EnvelopeConfig()

    def with_controller(self, controller: ControllerConfig) -> Scenario:
        return dataclasses.replace(self, controller=controller)

    def reference(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired position (K, 3), velocity (K, 3) and attitude q_d (K, 4) at times t_s."""
        t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
        quat = np.zeros((len(t_s), 4))
        quat[:, 0] = 1.0
        if self.kind == "aperture":
            pos = np.broadcast_to(self.goal, (len(t_s), 3)).copy()
            return pos, np.zeros((len(t_s), 3)), quat
        return self._waypoint_reference(t_s, quat)

    def _waypoint_reference(self, t_s, quat):
        wp = self.waypoints
        seg = np.diff(wp, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        s_end = np.concatenate([[0.0], np.cumsum(seg_len)])
        s = np.clip(self.speed_m_s * t_s, 0.0, s_end[-1])
        idx = np.clip(np.searchsorted(s_end, s, side="right") - 1, 0, len(seg) - 1)
        unit = seg / np.maximum(seg_len, 1e-12)[:, None]
        pos = wp[idx] + unit[idx] * (s - s_end[idx])[:, None]
        moving = self.speed_m_s * t_s < s_end[-1]
        vel = np.where(moving[:, None], unit[idx] * self.speed_m_s, 0.0)
        if self.yaw == "heading":
            # psi_d = atan2(dy_d, dx_d); a vertical segment keeps the heading before it.
            heading = np.arctan2(unit[:, 1], unit[:, 0])
            horizontal = np.hypot(unit[:, 0], unit[:, 1]) > 1e-9
            for i in range(1, len(heading)):
                if not horizontal[i]:
                    heading[i] = heading[i - 1]
            psi = heading[idx]
            quat[:, 0], quat[:, 3] = np.cos(psi / 2), np.sin(psi / 2)
        return pos, vel, quat


def _config_ref(value: str, base: Path) -> str:
    """`value` as a config name, or as a path relative to the scenario file's folder."""
    if value.endswith((".yaml", ".yml")) or "/" in value:
        path = Path(value).expanduser()
        return str(path if path.is_absolute() else (base / path).resolve())
    return value


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name or any scenario YAML file by path."""
    text = str(name_or_path)
    path = Path(text).expanduser()
    if not path.exists():
        path = builtin_path(text, "scenarios") or path
    if not (text.endswith((".yaml", ".yml")) or path.exists()):
        path = CONFIG_DIR / "scenarios" / f"{text}.yaml"
        if not path.exists():  # only names that load: the files that are there
            raise ConfigError(f"unknown scenario '{text}' (built in: "
                              f"{', '.join(builtin_names('scenarios'))}; or give a YAML path)")
    path = path.resolve()
    where = f"{path}: "
    raw = from_mapping(ScenarioFile, load_yaml(path), where)
    if raw.kind == "tracking":
        if raw.waypoints is None or raw.speed_m_s is None:
            raise ConfigError(f"{where}waypoints, speed_m_s: required for kind tracking")
        waypoints = np.array(raw.waypoints, dtype=float)
        if waypoints.ndim != 2 or waypoints.shape[1] != 3 or len(waypoints) < 2:
            raise ConfigError(f"{where}waypoints: expected a list of at least two [x, y, z]")
    elif raw.goal is None or raw.aperture is None:
        raise ConfigError(f"{where}goal, aperture: required for kind aperture")
    else:
        waypoints = None
    vehicle = load_vehicle(_config_ref(raw.vehicle, path.parent))
    return Scenario(
        name=path.stem, kind=raw.kind, description=raw.description, vehicle=vehicle,
        envelope=narrow_envelope(vehicle.envelope, raw.envelope, where),
        controller=load_controller(_config_ref(raw.controller, path.parent)),
        start=np.array(raw.start), duration_s=raw.duration_s, waypoints=waypoints,
        speed_m_s=raw.speed_m_s, yaw=raw.yaw,
        goal=None if raw.goal is None else np.array(raw.goal), aperture=raw.aperture)
