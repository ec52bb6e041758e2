"""The service configuration, `config/flightctl.yaml`, as a frozen, validated dataclass.

Every key has a unit and a range; a wrong value gives one error naming the file, the key
and what was expected (see `flightctl.config.from_mapping`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flightctl.config import (
    CONFIG_DIR,
    ConfigError,
    builtin_path,
    from_mapping,
    load_yaml,
    spec,
)
from flightctl.controllers import CONTROLLER_KINDS
from hw_interface.link import parse_udp_device

DEFAULT_CONFIG = CONFIG_DIR / "flightctl.yaml"
DEFAULT_BUDGET_FRACTION = 0.9
"""Default cycle budget, of the period: the rest (2 ms at 50 Hz) is the margin for the
scheduler's lateness after it. Within the budget, the rule of `flightctl.deadline`: the
feedback gets the budget less the measured 0.98 quantile of the work after it, each QP's
iterations are capped by the measured 0.9 quantile of their cost (half the period, with
a factor 3 on the median cost, cut normal ~14-iteration solves on a quiet machine)."""


@dataclass(frozen=True)
class LinkConfig:
    device: str = spec(doc="udpin:HOST:PORT (listen) or udpout:HOST:PORT",
                       default="udpin:127.0.0.1:14540")
    system_id: int = spec(1, 255, doc="our MAVLink system id (the vehicle's, as an onboard "
                          "computer)", default=1)
    component_id: int = spec(1, 255, doc="our component id (191 = onboard computer)",
                             default=191)
    vehicle_system_id: int = spec(1, 255, doc="system whose ODOMETRY and HEARTBEAT we trust",
                                  default=1)
    vehicle_component_id: int = spec(0, 255, doc="target component of actuator messages",
                                     default=1)
    command_sources: tuple[tuple[int, ...], ...] = spec(
        0, 255, doc="[system, component] pairs whose commands (arm, disarm, ...) are "
        "accepted; component 0 = any component of that system", default=[[1, 1], [255, 190]])
    heartbeat_period_s: float = spec(0.05, 10, "s", default=1.0)
    peer_timeout_s: float = spec(0.1, 60, "s", "peer counted lost after this", default=3.0)
    actuator_message: str = spec(choices=("hil_actuator_controls",
                                          "set_actuator_control_target"),
                                 default="hil_actuator_controls")
    rotor_order: tuple[int, ...] = spec(0, 3, doc="output channel of rotor i", length=4,
                                        default=[0, 1, 2, 3])
    quaternion_tolerance: float = spec(1e-6, 0.5, doc="max | |q| - 1 |", default=0.01)
    max_datagram_bytes: int = spec(280, 65535, "bytes", default=4096)
    tlog_path: str = spec(doc="telemetry log (.tlog); empty for none", default="")
    gcs_device: str = spec(doc="udpin:HOST:PORT where a ground station may connect (its "
                           "commands, setpoints; it gets heartbeats, texts, acks, never "
                           "the actuator stream); empty for none", default="")


@dataclass(frozen=True)
class EstimateConfig:
    """Plausibility of an ODOMETRY estimate (after the finiteness checks); an estimate
    outside these limits is rejected (IMPLAUSIBLE) and never reaches the controller."""

    flight_volume_min_enu_m: tuple[float, ...] = spec(-1e5, 1e5, "m", "flight volume "
                                                      "corner, world ENU", length=3,
                                                      default=[-50.0, -50.0, -1.0])
    flight_volume_max_enu_m: tuple[float, ...] = spec(-1e5, 1e5, "m", "opposite corner",
                                                      length=3, default=[50.0, 50.0, 50.0])
    flight_volume_margin_m: float = spec(0.0, 1e4, "m", "accepted beyond the volume",
                                         default=10.0)
    # limits: null is the vehicle's physical limit (flightctl/service/plausibility.py); a
    # value may only narrow it
    speed_max_m_s: float | None = spec(0.1, 340.0, "m/s", "largest plausible |v|",
                                       default=None)
    angular_rate_max_rad_s: float | None = spec(0.1, 100.0, "rad/s", "largest plausible "
                                                "body rate per axis", default=None)
    acceleration_max_m_s2: float | None = spec(0.1, 1000.0, "m/s^2", "largest plausible "
                                               "|dv/dt| between two estimates", default=None)
    angular_acceleration_max_rad_s2: float | None = spec(
        0.1, 1e5, "rad/s^2", "largest plausible per-axis |domega/dt| from the rotors",
        default=None)
    overshoot_s: float = spec(0.0, 10.0, "s", "the speed limit is the envelope's plus what "
                              "the vehicle gains in this time at its acceleration limit; the "
                              "rate limit what its angular acceleration reaches", default=1.0)
    gyro_full_scale_rad_s: float = spec(0.1, 100.0, "rad/s", "no estimate of a rate above "
                                        "the gyro's range (2000 deg/s = 34.9)", default=34.9)
    position_noise_m: float = spec(0.0, 100.0, "m", "two estimates may differ by this "
                                   "beyond speed x time", default=0.5)
    velocity_noise_m_s: float = spec(0.0, 100.0, "m/s", "... beyond acceleration x time",
                                     default=0.5)
    attitude_noise_rad: float = spec(0.0, 3.2, "rad", "... beyond rate x time", default=0.2)
    angular_rate_noise_rad_s: float = spec(0.0, 100.0, "rad/s", "... beyond angular "
                                           "acceleration x time", default=2.0)
    time_jump_tolerance_s: float = spec(0.01, 10.0, "s", "estimator time may run ahead of "
                                        "the local time elapsed by this much", default=0.5)
    noise_std: tuple[float, ...] = spec(0.0, 10.0, "m, m/s, 1, rad/s", "the estimate "
                                        "source's noise std of (r, v, q, w) per component "
                                        "(what parameter estimation, `estimation`, assumes)",
                                        length=4, default=[0.0, 0.0, 0.0, 0.0])
    latency_s: float = spec(0.0, 1.0, "s", "the estimate source's latency, measured to "
                            "received (as PX4's EKF2_EV_DELAY; for `estimation`)",
                            default=0.0)
    command_timing_std_s: float = spec(0.0, 0.1, "s", "how well `estimation` knows when "
                                       "a command took effect on the vehicle (its actuator "
                                       "update period / sqrt(12), plus jitter)",
                                       default=0.002)
    outlier_probability: float = spec(0.0, 0.1, "", "`estimation` ignores a sample whose "
                                      "innovation is this improbable (chi^2, 13 dof; 0: "
                                      "none), 3 in a row re-open its covariance",
                                      default=1e-6)


@dataclass(frozen=True)
class FailsafeConfig:
    stale_after_s: float = spec(0.001, 1.0, "s", "estimate older than this is stale (0.05: "
                                "three missed estimates at 50 Hz; 0.06 took three or four "
                                "periods by the rounding of 20 ms ages)", default=0.05)
    freeze_repeats: int = spec(1, 100, "messages", "accepted ODOMETRY identical to the one "
                               "before, in a row, that make the estimate frozen", default=2)
    attitude_fresh_s: float = spec(0.005, 1.0, "s", "ATTITUDE_QUATERNION older than this "
                                   "is not used", default=0.05)
    height_fresh_s: float = spec(0.01, 2.0, "s", "VFR_HUD (height, climb) older than this "
                                 "is not used", default=0.3)
    velocity_young_s: float = spec(0.0, 10.0, "s", "dead-reckoned horizontal velocity is "
                                   "believed this long after the last estimate", default=1.0)
    level_s: float = spec(0.0, 10.0, "s", "LEVEL holds the height this long, then DESCEND",
                          default=0.5)
    obstacle_margin_m: float = spec(0.0, 5.0, "m", "LEVEL/DESCEND hold this far from the "
                                    "scenario's aperture wall and keep-out boxes",
                                    default=0.1)
    descent_m_s: float = spec(0.1, 3.0, "m/s", "DESCEND's sink rate", default=0.5)
    descent_timeout_s: float = spec(0.0, 120.0, "s", "then hand over to the autopilot",
                                    default=20.0)
    recovery_valid_estimates: int = spec(1, 1000, "cycles", "consecutive fresh valid "
                                         "estimates before the controller is re-initialised",
                                         default=5)


@dataclass(frozen=True)
class RealtimeConfig:
    sched_fifo_priority: int = spec(0, 99, doc="SCHED_FIFO priority; 0 leaves the policy",
                                    default=0)
    cpu_affinity: tuple[int, ...] = spec(0, 1023, doc="CPUs to pin to; empty leaves it",
                                         default=[])
    mlockall: bool = spec(doc="lock current and future memory", default=False)
    gc_freeze: bool = spec(doc="freeze and disable the GC in flight, collect in slack",
                           default=True)
    overrun_fraction: float = spec(1.0, 10.0, "", "a cycle longer than this x period is an "
                                   "overrun", default=1.2)
    watchdog_ping_s: float = spec(0.05, 60.0, "s", "WATCHDOG=1 interval", default=0.5)
    cycle_budget_ms: float = spec(0.0, 10000.0, "ms", "most a cycle's work may take: a QP "
                                  "solve that would run past it fails (FALLBACK); 0: 0.9 "
                                  "of the period (see flightctl/deadline.py)", default=0.0)
    prewarm_every_s: float = spec(0.0, 60.0, "s", "disarmed: initialise the controller for "
                                  "arming in the air at the newest estimate, in the slack, "
                                  "at most this often (an arming at that very estimate, a "
                                  "vehicle on its stand, then does not initialise in its "
                                  "cycle); 0: off", default=0.5)
    affine_feedback: bool = spec(doc="the controller's feedback evaluates the prepared QP's "
                                 "solution as an affine map of the estimate, checked "
                                 "against every bound and multiplier sign, with ProxQP "
                                 "where it does not hold (controller `qp.affine_feedback`): "
                                 "the QP's work moves into the preparation, off the "
                                 "receive-to-send path (docs/results/service-overhead/"
                                 "feedback-s11); `sim` and campaigns keep it off, their "
                                 "total CPU per cycle is lower without it", default=True)


@dataclass(frozen=True)
class SigningSection:
    enabled: bool = spec(default=False)
    key_path: str = spec(doc="32 raw bytes or 64 hex chars, mode 0600", default="")
    timestamp_path: str = spec(doc="persisted signing timestamp", default="")
    link_id: int = spec(0, 255, default=0)
    future_tolerance_s: float = spec(0.0, 60.0, "s", "a received signing timestamp further "
                                     "ahead of the local clock is rejected", default=1.0)
    new_stream_window_s: float = spec(0.01, 60.0, "s", "the first packet of a stream after "
                                      "start may be at most this much older than the local "
                                      "clock", default=1.0)


@dataclass(frozen=True)
class PhaseConfig:
    """Flight phases (`flightctl.service.phases`): takeoff, hold, mission, offboard, land."""

    on_ground_height_m: float = spec(0.0, 2.0, "m", "armed this close above the floor: on "
                                     "the ground (IDLE), else in the air (MISSION at once)",
                                     default=0.1)
    idle_input_fraction: float = spec(0.0, 0.5, "", "rotor input on the ground while armed, "
                                      "as a fraction of hover", default=0.1)
    takeoff_height_m: float | None = spec(0.1, 100.0, "m", "height above the floor of a "
                                          "takeoff without one; null: the scenario's start",
                                          default=None)
    climb_m_s: float = spec(0.05, 3.0, "m/s", "takeoff reference climb rate", default=0.5)
    descent_m_s: float = spec(0.05, 2.0, "m/s", "landing reference sink rate", default=0.3)
    acceleration_m_s2: float = spec(0.1, 10.0, "m/s^2", "of the takeoff, landing and "
                                    "transfer references", default=1.0)
    takeoff_tolerance_m: float = spec(0.01, 1.0, "m", "TAKEOFF -> HOLD once the reference "
                                      "is up and the height this close", default=0.05)
    land_sink_m: float = spec(0.0, 1.0, "m", "the landing reference ends this far below the "
                              "floor (the thrust drops on contact)", default=0.5)
    touchdown_height_m: float = spec(0.0, 1.0, "m", "touchdown: estimate this close above "
                                     "the floor", default=0.1)
    touchdown_speed_m_s: float = spec(0.01, 2.0, "m/s", "touchdown: |vz| below this",
                                      default=0.2)
    touchdown_thrust_fraction: float = spec(0.05, 1.0, "", "touchdown: collective command "
                                            "below this fraction of hover", default=0.7)
    touchdown_s: float = spec(0.0, 5.0, "s", "touchdown: all three for this long, then "
                              "disarm", default=0.3)
    setpoint_timeout_s: float = spec(0.05, 10.0, "s", "OFFBOARD without a new setpoint for "
                                     "this long: HOLD at the last point", default=0.5)
    trajectory_speed_m_s: float = spec(0.05, 5.0, "m/s", "speed of a trajectory point "
                                       "sent without one", default=0.5)
    max_setpoint_jump_m: float = spec(0.05, 10.0, "m", "OFFBOARD position setpoints farther "
                                      "than this from the current reference are refused (a "
                                      "far target goes as TRAJECTORY_REPRESENTATION_WAYPOINTS, "
                                      "flown at the point's speed): setpoints alternating 2 m "
                                      "apart every cycle put the vehicle into the ground in 2 "
                                      "of 3 flights, 1 m apart it flew them in 2 of 2 (docs/"
                                      "results/faults/position-pingpong-probe)", default=1.0)
    max_yaw_rate_rad_s: float = spec(0.1, 10.0, "rad/s", "OFFBOARD setpoints with a faster "
                                     "yaw rate are refused (measured, track-A: 1 and 2 rad/s "
                                     "are followed, 20 rad/s averages out in the horizon and "
                                     "the heading barely moves: docs/results/faults/"
                                     "yaw-rate-setpoint-probe)", default=2.0)
    mission_start_tolerance_m: float = spec(0.01, 10.0, "m", "MISSION_START only this close "
                                            "to the scenario's start", default=0.3)
    auto_sortie: bool = spec(doc="after arming on the ground: take off, hold, fly the "
                             "mission, hold, land, disarm, without commands", default=False)
    auto_hold_s: float = spec(0.0, 60.0, "s", "auto_sortie: idle and hold this long between "
                              "steps", default=1.0)


@dataclass(frozen=True)
class ServiceConfig:
    scenario: str = spec(doc="built-in scenario name or YAML path: reference, vehicle, OCP")
    controller: str = spec(choices=CONTROLLER_KINDS, default="st-mpc")
    horizon: int | None = spec(2, 200, doc="override the OCP horizon N", default=None)
    rate_hz: float = spec(1.0, 1000.0, "Hz", "control loop rate", default=50.0)
    estimation: bool = spec(doc="estimate p = (gx, gy, gz, m_p) in flight with the "
                            "controller's `estimation` settings (`serve --estimate`)",
                            default=False)
    log_path: str = spec(doc="per-cycle JSON lines; empty for none", default="")
    log_prediction: bool = spec(doc="with log_path: also log the state, command, prediction "
                                "and tubes of each cycle (about 17 kB and 0.7 ms of JSON a "
                                "cycle at N = 25), so that `flightctl replay` draws them",
                                default=False)
    log_max_bytes: int = spec(0, 2**40, "bytes", "rotate the cycle log at this size; 0 "
                              "never", default=50_000_000)
    log_backups: int = spec(0, 100, "files", "rotated cycle logs kept (log_path.1 ..)",
                            default=3)
    link: LinkConfig = spec(default=LinkConfig())
    estimate: EstimateConfig = spec(default=EstimateConfig())
    failsafe: FailsafeConfig = spec(default=FailsafeConfig())
    realtime: RealtimeConfig = spec(default=RealtimeConfig())
    signing: SigningSection = spec(default=SigningSection())
    phases: PhaseConfig = spec(default=PhaseConfig())

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def cycle_budget_s(self) -> float:
        ms = self.realtime.cycle_budget_ms
        return ms * 1e-3 if ms > 0 else DEFAULT_BUDGET_FRACTION * self.period_s


def load_service_config(path: str | Path = DEFAULT_CONFIG, **overrides) -> ServiceConfig:
    """Read and validate a service YAML; `overrides` ("rate_hz", "link.device", ...) replace
    keys before validation, so they get the same checks and messages."""
    path = Path(path)
    if not path.exists():  # `config/flightctl.yaml` or `flightctl_experiment`: built in
        path = builtin_path(path) or path
    data = load_yaml(path)
    for dotted, value in overrides.items():
        if value is None:
            continue
        *outer, last = dotted.split(".")
        node = data
        for key in outer:
            node = node.setdefault(key, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{path}: {key}: expected a mapping")
        node[last] = value
    cfg = from_mapping(ServiceConfig, data, f"{path}: ")
    if cfg.signing.enabled and not (cfg.signing.key_path and cfg.signing.timestamp_path):
        raise ConfigError(f"{path}: signing: enabled needs key_path and timestamp_path")
    for i, pair in enumerate(cfg.link.command_sources):
        if len(pair) != 2 or not 1 <= pair[0] <= 255:
            raise ConfigError(f"{path}: link.command_sources[{i}]: expected [system 1..255, "
                              f"component 0..255], got {list(pair)}")
    ec = cfg.estimate
    if any(lo >= hi for lo, hi in zip(ec.flight_volume_min_enu_m, ec.flight_volume_max_enu_m,
                                      strict=True)):
        raise ConfigError(f"{path}: estimate.flight_volume_max_enu_m: expected above "
                          f"flight_volume_min_enu_m on every axis, got "
                          f"{list(ec.flight_volume_min_enu_m)} .. "
                          f"{list(ec.flight_volume_max_enu_m)}")
    try:
        parse_udp_device(cfg.link.device)
    except ValueError as exc:
        raise ConfigError(f"{path}: link.device: {exc}") from None
    if cfg.link.gcs_device and cfg.signing.enabled:
        raise ConfigError(f"{path}: link.gcs_device: not supported with signing.enabled "
                          f"(the ground station link would be unsigned)")
    if cfg.link.gcs_device:
        try:
            parse_udp_device(cfg.link.gcs_device)
        except ValueError as exc:
            raise ConfigError(f"{path}: link.gcs_device: {exc}") from None
    if cfg.realtime.cycle_budget_ms * 1e-3 > cfg.period_s:
        raise ConfigError(f"{path}: realtime.cycle_budget_ms: expected at most the period "
                          f"{cfg.period_s * 1e3:g} ms (rate_hz {cfg.rate_hz:g}), or 0 for "
                          f"{DEFAULT_BUDGET_FRACTION:g} of it, "
                          f"got {cfg.realtime.cycle_budget_ms:g}")
    if sorted(cfg.link.rotor_order) != [0, 1, 2, 3]:
        raise ConfigError(f"{path}: link.rotor_order: expected a permutation of 0..3, "
                          f"got {list(cfg.link.rotor_order)}")
    return cfg
