"""The ground under the SITL plant: a unilateral kinematic contact at the floor height.

Model (applied after each plant step, on the true state):

* contact when the CoM height z is at or below `floor_z_m` (the gear's height is folded
  into the floor: z = floor is the vehicle standing on its gear);
* the constraint is perfectly inelastic (restitution 0): z is projected back to the floor
  and a downward vz set to 0, so nothing bounces and nothing is stiff (no spring, no step
  size limit, stable at any plant rate);
* while in contact the gear holds the body level: the attitude is projected onto its yaw
  (roll and pitch 0) and the body rates zeroed; the horizontal velocity decays by Coulomb
  friction, |v_h| reduced by mu g dt per step (to 0, never reversed);
* a thrust above the weight lifts the body out of contact by itself (the free step leaves
  z above the floor, and nothing is projected).

The first contact after being airborne is a touchdown, classified by the vehicle's
`ground` limits (`flightctl.config.GroundConfig`): faster than the vertical or horizontal
speed limit, or more tilted than the tilt limit, is a crash; anything gentler a landing.
The figures are the plant's truth at the step that reached the floor, before projection.
"Airborne" is a state with hysteresis: set once the body has been more than
`AIRBORNE_CLEARANCE_M` above the floor, cleared by the touchdown. (It used to be the height
of the step before the contact alone: a descent at 0.5 m/s moves 1 cm a 20 ms step, so in
about 1 landing in 100 the last step before the floor ended within 0.1 mm above it, the
contact was no touchdown, and the vehicle sat on the ground with no landing to disarm on:
the fault tables' `timeout` outcomes, 4 of 250 flights in session 4.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightctl.config import GroundConfig

AIRBORNE_CLEARANCE_M = 1e-4
"""Above the floor by more than this: airborne (a resting body sits at the floor exactly)."""


@dataclass
class Touchdown:
    """The plant's truth at a touchdown; `landed` False: a crash."""

    t_s: float
    vertical_speed_m_s: float
    horizontal_speed_m_s: float
    tilt_deg: float
    landed: bool
    mode: str = ""


def tilt_deg(q_enu_flu: np.ndarray) -> float:
    """Angle between body z and world z, deg."""
    qx, qy = q_enu_flu[1], q_enu_flu[2]
    return math.degrees(math.acos(float(np.clip(1.0 - 2.0 * (qx * qx + qy * qy), -1.0, 1.0))))


def level_quaternion(q_enu_flu: np.ndarray) -> np.ndarray:
    """The attitude with the same yaw, roll and pitch 0."""
    w, x, y, z = q_enu_flu
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


class GroundContact:
    """Applies the contact to the plant's state after each step (see the module text)."""

    def __init__(self, cfg: GroundConfig, floor_z_m: float, gravity_m_s2: float):
        self.cfg = cfg
        self.floor_z_m = floor_z_m
        self.gravity_m_s2 = gravity_m_s2
        self.flying: bool | None = None    # airborne since the last contact; None: not yet seen

    def airborne(self, x: np.ndarray) -> bool:
        """Clear of the floor by more than `AIRBORNE_CLEARANCE_M` (this state alone)."""
        return float(x[2]) > self.floor_z_m + AIRBORNE_CLEARANCE_M

    def classify(self, x: np.ndarray, t_s: float) -> Touchdown:
        c = self.cfg
        vz, vh, tilt = -float(x[5]), float(np.hypot(x[3], x[4])), tilt_deg(x[6:10])
        landed = (vz <= c.crash_vertical_speed_m_s and vh <= c.crash_horizontal_speed_m_s
                  and tilt <= c.crash_tilt_deg)
        return Touchdown(t_s, vz, vh, tilt, landed)

    def apply(self, x_before: np.ndarray, x: np.ndarray, dt_s: float,
              t_s: float) -> tuple[np.ndarray, Touchdown | None]:
        """(state after contact, the touchdown if this step made one)."""
        if self.flying is None:
            self.flying = self.airborne(x_before)
        if float(x[2]) > self.floor_z_m:
            self.flying = self.flying or self.airborne(x)
            return x, None
        touchdown = self.classify(x, t_s) if self.flying else None
        self.flying = False
        x = x.copy()
        x[2] = self.floor_z_m
        x[5] = max(float(x[5]), 0.0)
        x[6:10] = level_quaternion(x[6:10])
        x[10:13] = 0.0
        vh = float(np.hypot(x[3], x[4]))
        if vh > 0.0:
            x[3:5] *= max(vh - self.cfg.friction * self.gravity_m_s2 * dt_s, 0.0) / vh
        return x, touchdown
