"""The simulated quadrotor: the controller's model with the TRUE parameters p = p_c + dp.

Differences from the prediction model, on purpose: a finer integrator (RK4 substeps), rotor
speed saturation, quaternion renormalisation. Safety is checked at every control sample,
where the discrete-time constraint (37) of the OCP is defined.

With a `ground` (`sitl.ground`), the floor is a contact the vehicle rests on, takes off
from and touches down on (TOUCHDOWN, or GROUND_COLLISION for a crash); without one, any
ground contact is a GROUND_COLLISION (an airborne flight has no business there).
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass

import numpy as np

from flightctl import codegen
from flightctl.config import GroundConfig, VehicleConfig
from flightctl.model import NP, continuous_dynamics, rk4
from flightctl.scenario import Aperture
from sitl.ground import GroundContact, Touchdown

DIVERGENCE_RADIUS_M = 100.0
GROUND_Z_M = 0.0


class PlantEvent(enum.Enum):
    APERTURE_VIOLATION = "aperture_violation"
    GROUND_COLLISION = "ground_collision"   # without a ground, any contact; with one, a crash
    TOUCHDOWN = "touchdown"                 # with a ground: a landing within its limits
    DIVERGED = "diverged"


@functools.lru_cache(maxsize=8)
def _plant_function(vehicle: VehicleConfig, dt_s: float, substeps: int):
    """(x, u, p) -> state after `substeps` RK4 substeps, renormalising q after each."""
    plant = rk4(continuous_dynamics(vehicle), dt_s, substeps, "plant_step",
                renormalise_quaternion=True)
    return codegen.compile_functions([plant], f"plant_{vehicle.name}_{substeps}",
                                    f"the {vehicle.name} plant")["plant_step"]


@dataclass
class PlantStep:
    x: np.ndarray
    event: PlantEvent | None


class Plant:
    """Integrates the true dynamics over one control period at a time."""

    def __init__(self, vehicle: VehicleConfig, period_s: float, x0: np.ndarray,
                 dp: np.ndarray | None = None, dp_at_s: float = 0.0, substeps: int = 8,
                 aperture: Aperture | None = None, floor_z_m: float = GROUND_Z_M,
                 ground: GroundConfig | None = None):
        self.vehicle = vehicle
        self.period_s = period_s
        self.nominal = np.array(vehicle.nominal_params)
        self.dp = np.zeros(NP) if dp is None else np.asarray(dp, dtype=float)
        true_mass = vehicle.payload_mass_kg + self.dp[3]
        if true_mass < 0:
            raise ValueError(f"payload mass {true_mass:.3f} kg < 0: dp[3] too negative")
        self.dp_at_s = dp_at_s
        self.aperture = aperture
        self.floor_z_m = floor_z_m
        self.ground = (None if ground is None
                       else GroundContact(ground, floor_z_m, vehicle.gravity_m_s2))
        self.touchdowns: list[Touchdown] = []
        self.u_min, self.u_max = vehicle.input_min, vehicle.input_max
        self.call = codegen.BufferedCall(_plant_function(vehicle, period_s, substeps))
        self.x_in, self.u_in, self.p_in = self.call.inputs
        self.x = np.array(x0, dtype=float)
        self.t_s = 0.0

    def params(self, t_s: float) -> np.ndarray:
        """True parameters at time t_s: nominal until dp_at_s, nominal + dp from then on."""
        return self.nominal + (self.dp if t_s >= self.dp_at_s else 0.0)

    def step(self, u: np.ndarray) -> PlantStep:
        """Apply the saturated input for one period; report the first safety event."""
        self.x_in[0] = self.x
        self.u_in[0] = np.clip(u, self.u_min, self.u_max)
        self.p_in[0] = self.params(self.t_s)
        self.call()
        x_before, self.x = self.x, self.call.outputs[0][0].copy()
        self.t_s += self.period_s
        if self.ground is not None:
            self.x, touchdown = self.ground.apply(x_before, self.x, self.period_s, self.t_s)
            if touchdown is not None:
                self.touchdowns.append(touchdown)
                return PlantStep(self.x, PlantEvent.TOUCHDOWN if touchdown.landed
                                 else PlantEvent.GROUND_COLLISION)
        return PlantStep(self.x, self.check(self.x))

    @property
    def on_ground(self) -> bool:
        return self.ground is not None and not self.ground.airborne(self.x)

    def check(self, x: np.ndarray) -> PlantEvent | None:
        r = x[0:3]
        if not np.all(np.isfinite(x)) or np.any(np.abs(r) > DIVERGENCE_RADIUS_M):
            return PlantEvent.DIVERGED
        if r[2] < self.floor_z_m and self.ground is None:
            return PlantEvent.GROUND_COLLISION
        if self.aperture is not None and self.aperture.violated(r):
            return PlantEvent.APERTURE_VIOLATION
        return None
