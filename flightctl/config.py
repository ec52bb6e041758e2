"""Validated, frozen configuration loaded from YAML.

Every field declares its unit and allowed range in its metadata; the loader rejects an
unknown key, a missing key, a wrong type or an out-of-range value with one message that
names the file, the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

CONFIG_FOLDERS = ("vehicles", "controllers", "scenarios")
"""Sub-folders of the built-in configuration; service configs sit at its top level."""


def builtin_config_dir() -> Path:
    """The built-in configuration: `config/` of the source checkout this code runs from
    (editable install, PYTHONPATH), else `flightctl/_config` of the installed wheel, which
    setup.py builds from that same folder (one copy, no drift)."""
    checkout = Path(__file__).resolve().parent.parent / "config"
    if (checkout / "scenarios").is_dir() and (checkout.parent / "pyproject.toml").is_file():
        return checkout
    return Path(str(importlib.resources.files("flightctl") / "_config"))


CONFIG_DIR = builtin_config_dir()


def builtin_names(folder: str = "") -> list[str]:
    """Names of the built-in files of `folder` ("" for the service configs) that exist."""
    return sorted(p.stem for p in (CONFIG_DIR / folder).glob("*.yaml"))


def builtin_path(text: str | Path, folder: str = "") -> Path | None:
    """The built-in file that `text` names ("iris_sim", "config/vehicles/iris_sim.yaml"), or
    None. A `config/...` path means the built-in configuration from any folder."""
    text = str(text)
    rel = Path(text[len("config/"):]) if text.startswith("config/") else None
    if rel is None and not text.endswith((".yaml", ".yml")) and "/" not in text:
        rel = Path(folder) / f"{text}.yaml"
    if rel is None:
        return None
    path = CONFIG_DIR / rel
    return path if path.is_file() else None


class ConfigError(ValueError):
    """A configuration file does not match its schema."""


def spec(lo: float | None = None, hi: float | None = None, unit: str = "", doc: str = "",
         default: Any = dataclasses.MISSING, length: int | None = None, choices: tuple = ()):
    """A dataclass field with its unit, allowed range [lo, hi] and, for lists, its length."""
    meta = {"lo": lo, "hi": hi, "unit": unit, "doc": doc, "length": length, "choices": choices}
    if isinstance(default, list | dict):
        return field(default_factory=lambda d=default: type(d)(d), metadata=meta)
    return field(default=default, metadata=meta)


def _expected(meta: dict, kind: str) -> str:
    parts = [kind]
    if meta.get("length"):
        parts.append(f"of length {meta['length']}")
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None or hi is not None:
        parts.append(f"in [{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]")
    if meta.get("choices"):
        parts.append("one of " + ", ".join(map(str, meta["choices"])))
    if meta.get("unit"):
        parts.append(f"({meta['unit']})")
    return " ".join(parts)


def _check_number(value: Any, meta: dict, where: str, kind: str, integer: bool = False):
    if isinstance(value, str) and not integer:
        # PyYAML follows YAML 1.1, which reads 1.0e6 (no exponent sign) as a string.
        try:
            value = float(value)
        except ValueError:
            pass
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if integer:
        ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok or not math.isfinite(float(value)):
        raise ConfigError(f"{where}: expected {_expected(meta, kind)}, got {value!r}")
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(f"{where}: expected {_expected(meta, kind)}, got {value!r}")
    return int(value) if integer else float(value)


def _convert(value: Any, tp: Any, meta: dict, where: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping of {tp.__name__} fields, got {value!r}")
        return from_mapping(tp, value, f"{where}.")
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(value, args[0], meta, where)
    if tp is float:
        return _check_number(value, meta, where, "a number")
    if tp is int:
        return _check_number(value, meta, where, "an integer", integer=True)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str) or (meta.get("choices") and value not in meta["choices"]):
            raise ConfigError(f"{where}: expected {_expected(meta, 'a string')}, got {value!r}")
        return value
    if origin is tuple:
        (item_tp, *_rest) = typing.get_args(tp)
        if not isinstance(value, list | tuple) or (
            meta.get("length") and len(value) != meta["length"]
        ):
            kind = "a list of " + ("numbers" if item_tp is float else item_tp.__name__)
            raise ConfigError(f"{where}: expected {_expected(meta, kind)}, got {value!r}")
        return tuple(_convert(v, item_tp, meta, f"{where}[{i}]") for i, v in enumerate(value))
    raise TypeError(f"unsupported config type {tp!r} at {where}")


def from_mapping(cls: type, data: dict, where: str):
    """Build the frozen dataclass `cls` from `data`.

    `where` is "<file>: " for a whole file, "<file>: outer." for a nested mapping; it
    prefixes the key in every error message, e.g. "config/x.yaml: weights.position".
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}{unknown[0]}: unknown key (allowed: {', '.join(fields)})")
    values = {}
    for name, f in fields.items():
        key = f"{where}{name}"
        if name not in data:
            has_default = (f.default is not dataclasses.MISSING
                           or f.default_factory is not dataclasses.MISSING)
            if has_default:
                continue
            raise ConfigError(f"{key}: missing key, expected {_expected(f.metadata, 'a value')}")
        values[name] = _convert(data[name], hints[name], dict(f.metadata), key)
    try:
        return cls(**values)
    except ConfigError as exc:  # a cross-field check of __post_init__: say where
        raise ConfigError(f"{where}{exc}") from None


def load_yaml(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a YAML file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file, expected YAML") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        problem = " ".join(str(exc).split())   # one line
        raise ConfigError(f"{path}: not valid YAML: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


def resolve(name_or_path: str | Path, folder: str) -> Path:
    """A config name (`iris_sim`) resolves to `config/<folder>/<name>.yaml`; a path is a path."""
    text = str(name_or_path)
    if text.endswith((".yaml", ".yml")) or "/" in text:
        path = Path(text).expanduser()
        return (path if path.exists() else builtin_path(text) or path).resolve()
    return CONFIG_DIR / folder / f"{text}.yaml"


# ---------------------------------------------------------------------------------------------
# Vehicle (Table II)


@dataclass(frozen=True)
class Rotor:
    angle_deg: float = spec(-360, 360, "deg", "rotor arm direction in the body FLU x-y plane")
    spin: str = spec(choices=("ccw", "cw"), doc="rotation seen from above; the reaction "
                                                "torque on the body is opposite")


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the world frame (ENU, z up)."""

    x_range_m: tuple[float, ...] = spec(-1e4, 1e4, "m", "x interval [min, max]", length=2)
    y_range_m: tuple[float, ...] = spec(-1e4, 1e4, "m", "y interval [min, max]", length=2)
    z_range_m: tuple[float, ...] = spec(-1e4, 1e4, "m", "z interval [min, max]", length=2)

    def __post_init__(self):
        for name in ("x_range_m", "y_range_m", "z_range_m"):
            lo, hi = getattr(self, name)
            if hi <= lo:
                raise ConfigError(f"box {name}: expected min < max, got [{lo}, {hi}]")

    @property
    def lower(self) -> tuple[float, float, float]:
        return (self.x_range_m[0], self.y_range_m[0], self.z_range_m[0])

    @property
    def upper(self) -> tuple[float, float, float]:
        return (self.x_range_m[1], self.y_range_m[1], self.z_range_m[1])


@dataclass(frozen=True)
class EnvelopeConfig:
    """The flight envelope: limits every plan keeps on every stage x_1..x_N and the plant's
    true trajectory is judged by (flightctl.envelope). A scenario may only narrow it."""

    floor_z_m: float = spec(-1e3, 1e3, "m", "the ground; z below it is ground contact",
                            default=0.0)
    floor_margin_m: float = spec(0, 10, "m", "plans keep z >= floor_z_m + floor_margin_m",
                                 default=0.3)
    ceiling_z_m: float | None = spec(-1e3, 1e3, "m", "optional upper z limit", default=None)
    max_tilt_deg: float = spec(1, 89, "deg", "angle between body z and world z", default=45.0)
    max_speed_horizontal_m_s: float = spec(0.1, 100, "m/s", "|(vx, vy)| limit", default=5.0)
    max_speed_vertical_m_s: float = spec(0.1, 100, "m/s", "|vz| limit", default=3.0)
    geofence: Box | None = spec(default=None, doc="optional box the vehicle stays inside")
    keep_out: tuple[Box, ...] = spec(default=(), doc="axis-aligned obstacles to stay out of")
    keep_out_margin_m: float = spec(0, 10, "m", "clearance plans keep from a keep-out box",
                                    default=0.3)

    def __post_init__(self):
        if self.ceiling_z_m is not None and (self.ceiling_z_m
                                             <= self.floor_z_m + self.floor_margin_m):
            raise ConfigError(f"envelope.ceiling_z_m: expected above floor_z_m + "
                              f"floor_margin_m = {self.floor_z_m + self.floor_margin_m}, "
                              f"got {self.ceiling_z_m}")


@dataclass(frozen=True)
class GroundConfig:
    """The landing gear on the ground (the SITL plant's contact, `sitl.ground`): a
    touchdown within every limit is a landing, any other a crash (the defaults are the
    fault campaigns' `landed` limits)."""

    crash_vertical_speed_m_s: float = spec(0.05, 20, "m/s", "touchdown faster: a crash",
                                           default=1.0)
    crash_horizontal_speed_m_s: float = spec(0.05, 20, "m/s", "touchdown faster: a crash",
                                             default=1.0)
    crash_tilt_deg: float = spec(1, 90, "deg", "touchdown more tilted: a crash",
                                 default=20.0)
    friction: float = spec(0, 5, "", "Coulomb friction coefficient of the gear on the ground",
                           default=0.5)


@dataclass(frozen=True)
class VehicleConfig:
    """Quadrotor physical parameters: nominal values p_c and the fixed ones."""

    name: str = spec(doc="vehicle name")
    mass_robot_kg: float = spec(0.05, 50, "kg", "m_r, mass without payload")
    payload_mass_kg: float = spec(0, 20, "kg", "m_p, nominal payload mass")
    com_offset_m: tuple[float, ...] = spec(-1, 1, "m", "g_C, nominal CoM offset in body FLU",
                                           length=3)
    inertia_kg_m2: tuple[float, ...] = spec(1e-5, 10, "kg m^2", "Ixx, Iyy, Izz", length=3)
    payload_offset_z_m: float = spec(-1, 1, "m", "d_z, payload position below the centre")
    thrust_coefficient: float = spec(1e-9, 1e-2, "N/(rad/s)^2", "k_f")
    moment_ratio_m: float = spec(0, 1, "m", "k_m, rotor drag torque per unit thrust")
    arm_length_m: float = spec(0.01, 5, "m", "l, centre to rotor axis")
    rotor_speed_min_rad_s: float = spec(0, 1e5, "rad/s")
    rotor_speed_max_rad_s: float = spec(1, 1e5, "rad/s")
    input_scale_rad2_s2: float = spec(1, 1e9, "(rad/s)^2",
                                      "u = rotor speed^2 / scale, so u is O(1) at hover")
    rotors: tuple[Rotor, ...] = spec(length=4, doc="rotor layout, in input order")
    gravity_m_s2: float = spec(9, 10.5, "m/s^2", default=9.81)
    envelope: EnvelopeConfig = spec(default=EnvelopeConfig(),
                                    doc="physical flight envelope; scenarios may narrow it")
    ground: GroundConfig = spec(default=GroundConfig(), doc="touchdown limits, friction")

    def __post_init__(self):
        if self.rotor_speed_max_rad_s <= self.rotor_speed_min_rad_s:
            raise ConfigError(f"vehicle {self.name}: rotor_speed_max_rad_s must exceed "
                              f"rotor_speed_min_rad_s")
        if self.hover_input >= self.input_max:
            raise ConfigError(f"vehicle {self.name}: hover needs {self.hover_input:.3f} per "
                              f"rotor, above the maximum {self.input_max:.3f}")
        if self.envelope.max_tilt_deg > self.altitude_holding_tilt_deg:
            raise ConfigError(f"vehicle {self.name}: envelope.max_tilt_deg: expected at most "
                              f"{self.altitude_holding_tilt_deg:.1f} deg, the largest tilt at "
                              f"which the maximum thrust holds altitude (thrust-to-weight "
                              f"{self.thrust_to_weight:.2f}), got {self.envelope.max_tilt_deg:g}")

    @property
    def mass_kg(self) -> float:
        return self.mass_robot_kg + self.payload_mass_kg

    @property
    def nominal_params(self) -> tuple[float, float, float, float]:
        """p_c = (gx, gy, gz, m_p)."""
        return (*self.com_offset_m, self.payload_mass_kg)

    @property
    def thrust_to_weight(self) -> float:
        """All rotors at full speed against the weight, nominal payload."""
        max_thrust_n = 4 * self.thrust_coefficient * self.rotor_speed_max_rad_s**2
        return max_thrust_n / (self.mass_kg * self.gravity_m_s2)

    @property
    def altitude_holding_tilt_deg(self) -> float:
        """The largest tilt at which full thrust still holds altitude: arccos(W / T_max)
        (the physical limit of `envelope.max_tilt_deg`, before any margin)."""
        return math.degrees(math.acos(min(1.0, 1.0 / self.thrust_to_weight)))

    @property
    def input_min(self) -> float:
        return self.rotor_speed_min_rad_s**2 / self.input_scale_rad2_s2

    @property
    def input_max(self) -> float:
        return self.rotor_speed_max_rad_s**2 / self.input_scale_rad2_s2

    @property
    def hover_input(self) -> float:
        """u_h = m g / (4 k_f), in input units, with the nominal parameters."""
        return (self.mass_kg * self.gravity_m_s2
                / (4 * self.thrust_coefficient * self.input_scale_rad2_s2))


# ---------------------------------------------------------------------------------------------
# Controller (Tables III and IV)


@dataclass(frozen=True)
class Weights:
    """Diagonal least-squares weights of the cost (35)/(36)."""

    position: tuple[float, ...] = spec(0, 1e6, "1/m^2", "Q_r diagonal", length=3)
    velocity: tuple[float, ...] = spec(0, 1e6, "s^2/m^2", "Q_v diagonal", length=3)
    attitude: tuple[float, ...] = spec(0, 1e6, "", "Q_q diagonal on (q q_d^-1)_v", length=3)
    angular_rate: tuple[float, ...] = spec(0, 1e6, "s^2/rad^2", "Q_w diagonal", length=3)
    input: tuple[float, ...] = spec(1e-9, 1e6, "1/u^2", "Q_u diagonal (positive)", length=4)


@dataclass(frozen=True)
class QPSettings:
    eps_abs: float = spec(1e-14, 1e-2, "", "ProxQP absolute tolerance", default=1e-8)
    max_iter: int = spec(1, 100000, "", "ProxQP outer (proximal) iterations", default=50)
    max_iter_in: int = spec(1, 100000, "", "ProxQP inner iterations per outer one; one solve "
                            "does at most max_iter * max_iter_in", default=20)
    soft_max_iter_in: int = spec(1, 100000, "", "ProxQP inner iterations per outer one of the "
                                 "soft QP (state rows soft); the hard attempt and hard QPs "
                                 "keep max_iter_in. At 50 the dive's deep-slack soft QPs no "
                                 "longer run 200-270 iterations (docs/results/envelope/"
                                 "s13-worst-cycle)", default=20)
    penalty_escalations: int = spec(0, 3, "", "soft state rows: how many times a soft QP "
                                    "that ends with a slack above SLACK_TOL (1e-7) and whose "
                                    "own row multipliers do not prove its hard QP infeasible "
                                    "is solved again with the slack penalty of its slacked "
                                    "groups 10x higher (the exact penalty needs c above the "
                                    "hard multipliers' sum per group; track-keep-out's "
                                    "feasible soft QPs need 1.1-500x slack_penalty: "
                                    "flightctl.qp.ProxQPSolver, docs/results/envelope/"
                                    "s14-penalty). 0: the slack stands; above 3 (c >= 1e8) "
                                    "ProxQP no longer solves them to quadprog's solution",
                                    default=0)
    predict_infeasibility: bool = spec(
        default=False, doc="soft state rows: after a cycle that hit infeasibility (a slack, a "
        "failed hard attempt) or came close (a row multiplier above 1 % of slack_penalty), "
        "solve the soft QP at once, prepared in the preparation phase, with a fresh "
        "equilibration and ProxQP's mu_in at 1e-2 (flightctl.rti, flightctl.qp). Opt-in: "
        "it cuts MPC's and ST-MPC's costliest infeasible cycles by about a quarter but not "
        "zoRO's, and moves most aperture flights (docs/results/envelope/infeasible-cycles); "
        "false: the hard attempt first in every cycle")
    reuse_certificate: bool = spec(
        default=True, doc="soft state rows: a tightened QP whose predecessor was infeasible is "
        "first tested with the predecessor's row multipliers (a Farkas test, "
        "qp.infeasibility_margin, microseconds); if they prove it infeasible, its hard attempt "
        "and soft QP are skipped and the cycle goes to the untightened QP at once: the same "
        "decision, proved, and the same solution (flightctl.rti.RTI.solve, "
        "docs/results/envelope/certificate-reuse); false: every tightened QP is tried hard")
    pair_certificate: bool = spec(
        default=True, doc="soft state rows: before any solve, a QP is tested for a Farkas "
        "certificate of one or two rows from its data alone (flightctl.qp.pair_certificate, "
        "tens of microseconds; one product with C where du = 0 meets the rows). Proved "
        "infeasible, a tightened QP goes to the untightened QP at once, and the untightened "
        "QP to its soft QP at once, skipping hard attempts that could only fail: the same "
        "decisions and solutions (docs/results/envelope/s10-first-cycle); false: hard "
        "attempts first")
    retry_declared_infeasible: bool = spec(
        default=False, doc="soft state rows: a hard attempt that ProxQP ends primal "
        "infeasible or at its cap (no certificate proving it infeasible) is solved once "
        "more as a hard QP, each row and its bounds divided by the row's 2-norm, a fresh "
        "equilibration and eps_primal_inf 1e-8, before the soft QP: of the recorded failed "
        "attempts that an LP finds feasible most are then solved (their solution, not the "
        "soft QP's: the same to the QP tolerance), and none that the LP finds infeasible "
        "(flightctl.qp.ProxQPSolver, docs/results/envelope/s11-worst-cycle). Opt-in: it "
        "moves the flights with such attempts at the QP tolerance; false: the soft QP "
        "decides every failed attempt")
    scaled_hard_attempt: bool = spec(
        default=False, doc="soft state rows: the hard attempt itself sees each row and its "
        "bounds divided by the row's 2-norm and ProxQP's eps_primal_inf at 1e-8 (the "
        "retry's scaling, qp.retry_declared_infeasible, applied to the first attempt), so "
        "that feasible QPs are not declared primal infeasible in the first place; row "
        "multipliers are scaled back, the QP and its solution are the same "
        "(flightctl.qp.ProxQPSolver, docs/results/envelope/s12-worst-cycle); false: "
        "the rows as built, ProxQP's eps_primal_inf 1e-4")
    hard_attempt_after_slack: bool = spec(
        default=False, doc="soft state rows: a plain or untightened QP whose predecessor needed "
        "a slack is tried hard first like any other (`qp.pair_certificate`'s test from the QP "
        "data decides, before the attempt, which go to the soft QP at once), instead of "
        "going to the soft QP at once on the predecessor's word: feasible ones cost a hard "
        "solve (9-17 ProxQP iterations) instead of the soft QP (42-56) "
        "(flightctl.rti.RTI._solve_soft_aware, docs/results/envelope/s12-worst-cycle); "
        "false: soft at once after a slack")
    untightened_soft_after_slack: bool = spec(
        default=False, doc="soft state rows: where the cycle's tightened QP needed a slack, "
        "its untightened re-solve goes to the soft QP at once instead of a hard attempt first "
        "(on track-keep-out that attempt ran to its cap before the same soft QP: worst cycle "
        "excess 1.58-1.76 -> 1.16-1.28 of the median; the same solutions, quadprog-checked) "
        "(flightctl.rti.RTI.solve, docs/results/envelope/s13-worst-cycle); false: as any "
        "untightened QP (qp.hard_attempt_after_slack and its predecessor decide)")
    affine_feedback: bool = spec(
        default=False, doc="the preparation phase also solves the prepared QP at the "
        "predicted state (dx0 = 0) and factorises the KKT system of that solution's active "
        "set: the solution and multipliers as affine functions of dx0 (flightctl.affine). "
        "The feedback phase then evaluates them at the estimate and checks primal "
        "feasibility and the active multipliers' signs (to eps_abs): where both hold, that "
        "is the QP's exact solution and no ProxQP solve or certificate runs; where not (the "
        "active set changed, a soft QP is due, no room before the deadline), the cycle "
        "solves as with false. Opt-in: the solution differs from ProxQP's at its tolerance "
        "(docs/results/service-overhead/feedback-s11)")
    affine_feedback_steps: int = spec(
        0, 10, "", "with affine_feedback, where the affine map does not hold at the "
        "estimate (the active set changed): at most this many primal-dual active-set steps "
        "(a KKT solve each) from the map's active set, accepted only where every optimality "
        "condition then holds (flightctl.affine); 0: ProxQP at once", default=0)


@dataclass(frozen=True)
class EstimationConfig:
    """Online estimation of p = (gx, gy, gz, m_p) (`flightctl.estimation`)."""

    enabled: bool = spec(default=False, doc="estimate p in flight; the prediction uses p_hat")
    confidence: float = spec(0.5, 0.999999, "", "probability that the tube ellipsoid "
                             "contains the true p (chi^2, 4 dof)", default=0.99)
    tube_quantile: str = spec(choices=("ellipsoid", "per-row"), default="ellipsoid",
                              doc="what `confidence` is the probability of: the tube "
                                  "ellipsoid W = c P containing p (c the chi^2(4) "
                                  "quantile: every row's tightening holds together), or each "
                                  "tightened row on its own (c the chi^2(1) quantile: "
                                  "P(|theta' (p - p_hat)| <= rho) = confidence per row, the "
                                  "back-off of a chance constraint; the ellipsoid then holds "
                                  "p with chi^2_4(c), 84.4 % at 0.99). Both capped at the "
                                  "prior box")
    innovation_std: tuple[float, ...] = spec(
        1e-9, 10, "m, m/s, 1, rad/s", "R of the filter on p alone (exact state estimates) "
        "in the service, and in-process with `exact_sample_noise: innovation_std`: "
        "one-step prediction error std of (r, v, q, w) per component, a loose bound on the "
        "model error that also covers the service's timing", length=4,
        default=[1e-4, 2e-3, 1e-4, 1e-2])
    exact_sample_noise: str = spec(
        choices=("innovation_std", "model_error_std"), default="innovation_std",
        doc="R of the filter on p alone where the loop's samples are exact (the in-process "
            "sim and campaigns: the state estimate is the plant's state, one period, the "
            "command in effect at once): `innovation_std` (a loose bound that also covers "
            "the service's timing) or `model_error_std` (the model's own one-step error, all "
            "that such a sample's innovation holds at the true p; still cautious: closed-"
            "loop NEES 0.1-0.4 in the first cycles against 4, docs/results/wave3/s10-"
            "consistency; W(k0) is then tiny and a rollout's estimator learns its dp within "
            "the horizon: track-A's coverage of the adaptive loop is 89.5 % at stage 4, of "
            "the tubes' own promise (the plan's model held) >= 99.0 % on stages 1-12, "
            "docs/results/wave3/s14-pair). The service's samples keep "
            "`innovation_std` (the default)")
    model_error_std: tuple[float, ...] = spec(
        1e-9, 10, "m, m/s, 1, rad/s", "Q of the joint filter on (x, p) (noisy state "
        "estimates): the model's own one-step error std of (r, v, q, w) per component, the "
        "state-estimate noise not included (that is `estimate.noise_std`); the default is "
        "about twice the largest error of the in-process sim (RK4 against the plant's "
        "substeps, on track-A and the aperture)", length=4, default=[1e-7, 3e-6, 5e-8, 2e-7])
    random_walk: tuple[float, ...] = spec(
        0, 10, "m/s^0.5, m/s^0.5, m/s^0.5, kg/s^0.5", "how fast p may drift between "
        "payload changes (random walk std per sqrt(s); a change itself is the jump test's)",
        length=4, default=[1e-6, 1e-6, 1e-6, 1e-5])
    prior_std_factor: float = spec(0.1, 100, "", "prior std of p = factor * Delta p_max",
                                   default=1.0)
    iterations: int = spec(1, 20, "", "Gauss-Newton iterations per update (1: the plain "
                           "EKF; more: the iterated EKF, which stops once a step is below 1 % "
                           "of the posterior std, typically after 2)", default=8)
    com_bound_m: tuple[float, ...] = spec(0, 1, "m", "|g_i| <= bound: the CoM stays within "
                                          "the airframe", length=3, default=[0.1, 0.1, 0.1])
    payload_mass_range_kg: tuple[float, ...] = spec(0, 20, "kg", "physical m_p interval",
                                                    length=2, default=[0.0, 1.0])
    jump_window: int = spec(1, 1000, "cycles", "samples of the payload-change test",
                            default=10)
    jump_false_alarm: float = spec(1e-12, 0.1, "", "probability that one test fires with no "
                                   "change (sets the chi^2 threshold)", default=1e-6)
    mhe_start_samples: int = spec(0, 100, "samples", "joint filter (noisy state estimates): "
                                  "for the first K samples after a start, a reset or a "
                                  "detected payload change, the estimate is the batch MAP of "
                                  "(x_0, p) over all samples so far (prior + every one-step "
                                  "prediction through the controller's model), relinearised "
                                  "at its own iterate (Gauss-Newton), covariance from its "
                                  "Hessian; then the recursive filter from that mean and "
                                  "covariance. 0 (default): the filter from the first sample, "
                                  "overconfident in the start transient (track-B NEES 7.39 "
                                  "over cycles 1-25, band [2.86, 5.33], p outside c P in "
                                  "12.8 % of them). 5 with `mhe_cycle_steps` 2 makes it "
                                  "consistent (4.13, 1.2 %; docs/results/wave3/s11-start) at "
                                  "0.09-0.17 ms in its cycles 2-5 and 0.150-0.19 ms in its "
                                  "first (replayed, load 6-9; the filter alone 0.04-0.09 ms "
                                  "in the same cycles; docs/results/wave3/s12-start): not "
                                  "below the issue's 0.15 ms per cycle in its first cycle, so "
                                  "opt-in. 25 with `mhe_cycle_steps` 0: s10-mhe's, 0.9-1.3 ms "
                                  "per cycle", default=0)
    mhe_iterations: int = spec(1, 20, "", "Gauss-Newton evaluations per sample of the "
                               "moving-horizon start (warm-started at the previous sample's "
                               "optimum; stops once a step is below 1e-3 of the posterior std)",
                               default=6)
    mhe_cycle_steps: int = spec(0, 2000, "samples", "moving-horizon start: at most this many "
                                "model steps per sample (one Gauss-Newton evaluation over n "
                                "samples is n of them), so sample n gets at most "
                                "max(1, this // n) of `mhe_iterations`; bounds the start's cost "
                                "per cycle; with a bound each sample's iterations start from "
                                "the filter's update of the previous optimum (one "
                                "linearisation of the filter, not its iterations). 2 with "
                                "`mhe_start_samples` 5: two evaluations at the first sample "
                                "(in one compiled call), one at each later one. 0: no bound, "
                                "from the previous optimum (s10-mhe's flights)", default=0)
    first_sample_feedback: str = spec(
        choices=("off", "weight", "model"), default="off",
        doc="cycle 1's QP is prepared before any sample exists (the first completes with "
            "cycle 1's state estimate), so it has the nominal p and the prior box: 'model' "
            "updates the estimator with that sample in cycle 1's feedback phase and builds "
            "the QP again, linearised at the new p_hat with tubes of the new W (from the "
            "same solution and gains); 'weight' re-tightens it with the new W only (the "
            "model keeps the nominal p: worse on track-B, docs/results/wave3/s12-trackB). "
            "One estimator update, one tube propagation and one preparation in that one "
            "feedback phase (the service's too, timed on the estimates' clock). 'off' "
            "(default): the sample waits for the preparation")
    model_change_iterations: int = spec(0, 20, "", "ST-MPC: when a preparation moves the "
                                        "prediction model's p by more than "
                                        "`model_change_threshold`, solve the new tightened QP "
                                        "at its own predicted start state and recompute its "
                                        "gains and tubes this many times (as "
                                        "`initial_tube_iterations` at the start), so that the "
                                        "next command's QP and tubes belong to the model it "
                                        "flies; 0: one RTI step per cycle whatever the "
                                        "estimate did (the flights before this setting); "
                                        "2 fixes the heavy aperture points at Q_v 0.02 but "
                                        "breaks two at Q_v 0.05 (docs/results/estimation/"
                                        "heavy-aperture-st-mpc)", default=0)
    model_change_threshold: float = spec(0, 100, "", "a change of p_hat counts as a model "
                                         "change above this norm of "
                                         "(p_hat - p_model) / Delta p_max (the prior box as "
                                         "unit; about 1e-3 per cycle once converged, 1.4 and "
                                         "0.8 in the first two updates of a 0.1 kg payload)",
                                         default=0.1)
    tube_learning: str = spec(
        choices=("off", "estimator-gain"), default="off",
        doc="ST-MPC, ST-MPC-LQR with the filter on p alone: what the input tubes assume the "
            "estimate does over the horizon. 'off' (default): nothing, the paper's tubes of a "
            "fixed model (Theta_i = F~_i Pi_i). 'estimator-gain': it keeps learning, and the "
            "re-planned inputs follow it: Theta_i = F~_i Pi_i + G (I - Phi_{i-1}) L, G = "
            "du_0/dp_hat of the QP just solved (its gain problem's Riccati recursion with the "
            "model's defects M_i delta and u_ref(m_hat) as affine terms), I - Phi_j the part "
            "of p - p_hat the filter learns in j samples along the plan (its P, R, Q and the "
            "plan's M), L L' = W. Where R is the model's own error (exact_sample_noise: "
            "model_error_std) the filter learns 10-26 % of p - p_hat in 1-4 samples, and the "
            "fixed-model tubes cover the adaptive loop in 89.5 % at track-A's stage 4; with "
            "this 99.6 %, worst 98.0 % (docs/results/wave3/s14-pair). numpy: +3 ms of "
            "preparation (median 2.4 -> 5.5 ms at load 4), so for the in-process sim")

    def __post_init__(self):
        lo, hi = self.payload_mass_range_kg
        if hi <= lo:
            raise ConfigError(f"estimation.payload_mass_range_kg: expected [lo, hi] with "
                              f"hi > lo (kg), got {[lo, hi]}")


@dataclass(frozen=True)
class ControllerConfig:
    name: str = spec(doc="settings name")
    dt_s: float = spec(1e-3, 1.0, "s", "OCP step delta_t")
    horizon: int = spec(2, 200, "", "N, number of OCP stages")
    weights: Weights = spec(doc="cost weights")
    terminal_weight_factor: float = spec(0, 1e6, "", "l_N = factor * l_x")
    prox_regularisation: float = spec(1e-9, 1e3, "", "varrho of Remark 4")
    param_deviation_max: tuple[float, ...] = spec(0, 10, "m, m, m, kg",
                                                  "Delta p_max of (gx, gy, gz, m_p)", length=4)
    gains: str = spec(choices=("riccati", "kkt-lu"), default="riccati",
                      doc="route to the MPC gains")
    tube_gains: str = spec(choices=("paper", "infinite-tail", "receding"),
                           default="infinite-tail",
                           doc="gains the tubes are propagated with: the paper's F~_{k+i|k+i} "
                               "(31); the same with the infinite-horizon cost-to-go of the "
                               "last stage as terminal cost of the gain problem; or a "
                               "receding full-horizon gain per stage")
    remark3: str = spec(choices=("all-stages", "own-stage"), default="own-stage",
                        doc="where an input bound active only because of the tightening is "
                            "left out of the tube gains: at every stage (the paper's Remark "
                            "3) or only at its own stage (kept in the cost-to-go behind it)")
    task_tubes: bool = spec(default=False, doc="tighten h(x,u) by its tube rho^h too")
    tube_alignment: str = spec(choices=("time", "index"), default="index",
                               doc="ST-MPC, ST-MPC-LQR: which stages of the solved plan the "
                                   "tubes of the next QP are propagated along (its stage i "
                                   "is the solved plan's stage i + 1 in time, Pi_0 = 0 at "
                                   "the next QP's start): 'index', along stages 0..N-1, "
                                   "F_{k|k} first (the default, as flown since the first "
                                   "session); 'time', along the stages the next QP tightens "
                                   "(A, B, M, F~ of stages 1..N, the last held as the shift "
                                   "holds it; opt-in: measured in docs/results/envelope/"
                                   "s13-aperture-low). zoRO keeps 'index'")
    initial_tube_iterations: int = spec(0, 20, "", "ST-MPC: after Alg. 1 L1-L4 (the OCP "
                                        "solved without tubes, its tubes, the first QP), "
                                        "solve the tightened QP at the same state and time "
                                        "and recompute its gains and tubes this many times, "
                                        "so that the first command's tubes come from the "
                                        "active set of the problem they tighten (Remark 3); "
                                        "0: L1-L4 only, as the paper", default=2)
    task_tube_gains: str = spec(choices=("all-stages", "input-tubes"), default="all-stages",
                                doc="gains the state tubes of the task tubes rho^h (10) are "
                                    "propagated with (ST-MPC with remark3 own-stage; "
                                    "elsewhere both are the input tubes' gains): the "
                                    "all-stages Remark 3 gains of the same gain problem, or "
                                    "the input tubes' own-stage gains")
    aperture_lookahead_s: float = spec(0, 10, "s", "a stage carries the aperture row (38) "
                                       "when its guess's straight path at its own velocity "
                                       "reaches the footprint within this time (0: only "
                                       "over the footprint, the paper's (38))", default=0.0)
    tube_cap_fraction: float = spec(0, 1, "", "rho <= fraction * min(u_h - u_min, u_max - u_h)",
                                    default=0.75)
    qp: QPSettings = spec(default=QPSettings(), doc="feedback QP solver settings")
    envelope: bool = spec(default=True, doc="the OCP keeps the flight envelope (false: it "
                          "ignores it, as before issue 11; the plant still judges it)")
    envelope_tubes: bool = spec(default=True, doc="tighten the envelope rows by their task "
                                "tubes rho^h (10); standard MPC has none")
    task_tube_curvature: bool = spec(default=False, doc="add to the task tubes of the curved "
                                     "envelope rows (tilt, horizontal speed) the second-order "
                                     "remainder of h over the tube (flightctl.envelope)")
    strict: bool = spec(default=False, doc="the paper's semantics: hard state constraints, an "
                        "infeasible QP is a failure and is not re-solved untightened")
    slack_penalty: float = spec(1e-3, 1e9, "", "weight c of the exact L1 penalty c * sum(s) on "
                                "the state-constraint slacks; exact while c > max |mu| of the "
                                "hard QP's row multipliers", default=1e4)
    estimation: EstimationConfig = spec(default=EstimationConfig(),
                                        doc="online estimation of p (off by default)")


def load_vehicle(name_or_path: str | Path) -> VehicleConfig:
    path = resolve(name_or_path, "vehicles")
    return from_mapping(VehicleConfig, load_yaml(path), f"{path}: ")


def load_controller(name_or_path: str | Path) -> ControllerConfig:
    path = resolve(name_or_path, "controllers")
    return from_mapping(ControllerConfig, load_yaml(path), f"{path}: ")


def replace_path(cfg, dotted: str, value: Any, where: str = "override: "):
    """Return `cfg` with the (possibly nested, dotted) field set, validated like YAML input."""
    head, _, rest = dotted.partition(".")
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    if head not in fields:
        raise ConfigError(f"{where}{head}: unknown key (allowed: {', '.join(fields)})")
    if rest:
        return dataclasses.replace(cfg, **{head: replace_path(getattr(cfg, head), rest, value,
                                                               f"{where}{head}.")})
    hints = typing.get_type_hints(type(cfg))
    meta = dict(fields[head].metadata)
    if typing.get_origin(hints[head]) is tuple and isinstance(value, int | float):
        value = [value] * (meta.get("length") or 1)
    return dataclasses.replace(cfg, **{head: _convert(value, hints[head], meta,
                                                      f"{where}{head}")})
