"""Rotor units, the one place that converts them: model input u, rotor speed, wire control.

* u [-] is the controller's input: rotor speed squared / `VehicleConfig.input_scale_rad2_s2`
  (so u is O(1) at hover, see `flightctl.model`).
* w [rad/s] is the rotor speed, between the vehicle's idle `rotor_speed_min_rad_s` and
  `rotor_speed_max_rad_s`.
* c [-] is the normalised actuator control on the wire, c = (w - w_min) / (w_max - w_min)
  in [0, 1]: linear in speed, not thrust (`hw_interface.actuators` puts c in the
  MAVLink message and takes it out again; it only knows c).

The service converts u -> w -> c with `RotorUnits`, the SITL vehicle c -> w -> u with the
same object, so the two sides can never disagree. On the command path the one finiteness
check and the one clip are in `speeds_from_input`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightctl.config import VehicleConfig

NUM_ROTORS = 4


class NonFiniteCommand(ValueError):
    """A rotor command with NaN or inf: it must never leave the process."""


@dataclass(frozen=True)
class RotorUnits:
    """The vehicle's rotor speed range and input scale; see the module docstring."""

    speed_min_rad_s: float
    speed_max_rad_s: float
    input_scale_rad2_s2: float

    @classmethod
    def of(cls, vehicle: VehicleConfig) -> RotorUnits:
        return cls(vehicle.rotor_speed_min_rad_s, vehicle.rotor_speed_max_rad_s,
                   vehicle.input_scale_rad2_s2)

    @property
    def input_min(self) -> float:
        return self.speed_min_rad_s ** 2 / self.input_scale_rad2_s2

    @property
    def input_max(self) -> float:
        return self.speed_max_rad_s ** 2 / self.input_scale_rad2_s2

    # -- command path (service) ------------------------------------------------------------
    def speeds_from_input(self, u) -> np.ndarray:
        """Rotor speeds [rad/s] (4,) for model inputs u (4,), clipped to the speed range.

        Raises NonFiniteCommand for a non-finite u (or a wrong shape): the caller replaces
        the command (failsafe), it never clips a NaN into range.
        """
        return np.array(self._clipped_speeds(u))

    def speeds_and_controls(self, u) -> tuple[list[float], list[float]]:
        """`speeds_from_input` and `controls_from_speeds` in one pass on Python floats:
        (rotor speeds [rad/s], wire controls), both as lists of 4, the same numbers bit for
        bit (the service's command path, every cycle; numpy's two array operations on a
        4-vector cost more than the arithmetic). Raises NonFiniteCommand as
        `speeds_from_input`."""
        speeds = self._clipped_speeds(u)
        lo, span = self.speed_min_rad_s, self.speed_max_rad_s - self.speed_min_rad_s
        return speeds, [(w - lo) / span for w in speeds]

    def _clipped_speeds(self, u) -> list[float]:
        """The command path's one finiteness check and one clip: speeds [rad/s] as floats."""
        u = np.asarray(u, dtype=float)
        values = u.tolist()
        if u.shape != (NUM_ROTORS,) or not all(map(math.isfinite, values)):
            raise NonFiniteCommand(f"rotor command u = {values}")
        # on Python floats, the same operations as numpy's (bit for bit) at a fifth of
        # the cost on a 4-vector (the command path runs this every cycle)
        lo, hi, scale = self.speed_min_rad_s, self.speed_max_rad_s, self.input_scale_rad2_s2
        return [min(max(math.sqrt(max(v, 0.0) * scale), lo), hi) for v in values]

    def controls_from_speeds(self, w_rad_s) -> np.ndarray:
        """Wire controls c in [0, 1] (rotor order) for speeds in the range."""
        span = self.speed_max_rad_s - self.speed_min_rad_s
        return (np.asarray(w_rad_s, dtype=float) - self.speed_min_rad_s) / span

    # -- vehicle side (SITL) ---------------------------------------------------------------
    def speeds_from_controls(self, c) -> np.ndarray:
        """Rotor speeds [rad/s] for wire controls c, clipped to [0, 1] first."""
        c = np.clip(np.asarray(c, dtype=float), 0.0, 1.0)
        return self.speed_min_rad_s + c * (self.speed_max_rad_s - self.speed_min_rad_s)

    def input_from_speeds(self, w_rad_s) -> np.ndarray:
        """Model inputs u for rotor speeds [rad/s]."""
        return np.square(np.asarray(w_rad_s, dtype=float)) / self.input_scale_rad2_s2
