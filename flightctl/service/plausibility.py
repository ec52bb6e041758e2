"""What a state estimate of this vehicle can physically be: limits derived from its
parameters (thrust-to-weight ratio, rotor torques, inertia) and its flight envelope, which
the service's `estimate` section may only narrow.

* acceleration: |dv/dt| <= T_max / m_robot + g (full thrust, any attitude, no payload);
* angular acceleration: |dw_i/dt| <= tau_max_i / I_i per body axis, tau_max from the
  allocation matrix over the rotor range, plus the gyroscopic part |I^-1 (w x I w)| <=
  |w|^2 max|I_j - I_k| / min I at the last accepted rate (it dominates at high rates: at
  35 rad/s on the Iris, 1100 rad/s^2 against 68);
* speed: the envelope's speed (|v_h|, |v_z| limits combined) plus what the vehicle can gain
  at its acceleration limit in `overshoot_s`: a vehicle is never faster unless something
  other than its rotors (a crash, a fall of more than that) drives it;
* angular rate: what the angular acceleration limit reaches in `overshoot_s`, at most the
  gyro's full scale (no estimate can measure more).

The gate (`hw_interface.odometry.Plausibility`) checks each estimate against the speed and
rate limits, and each against the last accepted one: position, velocity, attitude and rate
may change by at most (limit x elapsed estimator time + a noise tolerance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightctl.config import ConfigError, VehicleConfig
from flightctl.model import allocation_matrix
from hw_interface.odometry import Plausibility


@dataclass(frozen=True)
class PhysicalLimits:
    acceleration_max_m_s2: float
    angular_acceleration_max_rad_s2: float   # the largest of the three body axes
    speed_max_m_s: float
    angular_rate_max_rad_s: float
    gyroscopic_factor: float                 # max|I_j - I_k| / min I


def physical_limits(vehicle: VehicleConfig, overshoot_s: float,
                    gyro_full_scale_rad_s: float) -> PhysicalLimits:
    """The limits described in the module docstring."""
    T = allocation_matrix(vehicle)                          # (f, tau_x, tau_y, tau_z) = T u
    u_lo, u_hi = vehicle.input_min, vehicle.input_max
    hi = np.maximum(T * u_lo, T * u_hi).sum(axis=1)         # max of each row over the box
    lo = np.minimum(T * u_lo, T * u_hi).sum(axis=1)
    reach = np.maximum(np.abs(hi), np.abs(lo))
    accel = reach[0] / vehicle.mass_robot_kg + vehicle.gravity_m_s2
    alpha = float(np.max(reach[1:] / np.asarray(vehicle.inertia_kg_m2)))
    env = vehicle.envelope
    speed = math.hypot(env.max_speed_horizontal_m_s, env.max_speed_vertical_m_s)
    inertia = np.asarray(vehicle.inertia_kg_m2)
    gyroscopic = float((inertia.max() - inertia.min()) / inertia.min())
    return PhysicalLimits(float(accel), alpha, speed + float(accel) * overshoot_s,
                          min(gyro_full_scale_rad_s, alpha * overshoot_s), gyroscopic)


def _narrowed(where: str, configured: float | None, physical: float, unit: str) -> float:
    if configured is None:
        return physical
    if configured > physical:
        raise ConfigError(f"{where}: expected at most the vehicle's physical limit "
                          f"{physical:.4g} {unit} (or null for it), got {configured:g}")
    return configured


def plausibility_for(cfg, vehicle: VehicleConfig, where: str = "estimate") -> Plausibility:
    """The gate's limits: the vehicle's physical ones narrowed by `cfg` (`EstimateConfig`);
    a configured limit above the physical one is a ConfigError naming the key."""
    phys = physical_limits(vehicle, cfg.overshoot_s, cfg.gyro_full_scale_rad_s)
    m = cfg.flight_volume_margin_m
    return Plausibility(
        tuple(v - m for v in cfg.flight_volume_min_enu_m),
        tuple(v + m for v in cfg.flight_volume_max_enu_m),
        _narrowed(f"{where}.speed_max_m_s", cfg.speed_max_m_s, phys.speed_max_m_s, "m/s"),
        _narrowed(f"{where}.angular_rate_max_rad_s", cfg.angular_rate_max_rad_s,
                  phys.angular_rate_max_rad_s, "rad/s"),
        cfg.time_jump_tolerance_s,
        acceleration_max_m_s2=_narrowed(f"{where}.acceleration_max_m_s2",
                                        cfg.acceleration_max_m_s2,
                                        phys.acceleration_max_m_s2, "m/s^2"),
        angular_acceleration_max_rad_s2=_narrowed(
            f"{where}.angular_acceleration_max_rad_s2", cfg.angular_acceleration_max_rad_s2,
            phys.angular_acceleration_max_rad_s2, "rad/s^2"),
        gyroscopic_factor=phys.gyroscopic_factor, position_noise_m=cfg.position_noise_m,
        velocity_noise_m_s=cfg.velocity_noise_m_s, attitude_noise_rad=cfg.attitude_noise_rad,
        angular_rate_noise_rad_s=cfg.angular_rate_noise_rad_s)


__all__ = ["PhysicalLimits", "physical_limits", "plausibility_for"]
