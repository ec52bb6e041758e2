"""The command output: model input u -> rotor speeds -> the configured actuator message.

The one conversion (`flightctl.rotors.RotorUnits`) does the one finiteness check and the
one clip of the command path; `hw_interface.actuators` only checks that what it puts on the
wire is a control in [0, 1].
"""

from __future__ import annotations

import numpy as np

from flightctl.rotors import RotorUnits
from hw_interface.actuators import ActuatorOutput


class CommandOutput:
    """Builds the actuator message for a command; remembers the last speeds sent."""

    def __init__(self, units: RotorUnits, actuators: ActuatorOutput, *,
                 compiled: bool = True):
        self.units = units
        self.actuators = actuators
        self.last_speeds_rad_s: list[float] = [0.0] * 4    # rad/s, as sent (the record's)
        self.compiled = None
        self.compiled_count = self.python_count = 0     # commands built by each path
        if compiled:
            # u -> frame in one C call (`flightctl.service.command_frame`); None: Python
            from flightctl.service.command_frame import compiled_path
            self.compiled = compiled_path(units, actuators)

    def encode(self, mav, u_model, armed: bool, time_s: float):
        """The message for model inputs `u_model` (4,); disarmed: rotors 0, whatever u.

        Raises flightctl.rotors.NonFiniteCommand for a non-finite u (nothing is built).
        A list of 4 floats or a float 4-vector goes through the compiled path when there is
        one; whatever it refuses, and anything else, through the Python path below (the
        same numbers, the same exceptions).
        """
        path = self.compiled
        if path is not None:
            # the failsafe's command is a list of floats; the C function takes a list of
            # 4 exact floats and leaves anything else to the Python path
            u = (u_model if type(u_model) is list
                 else u_model.tolist() if (type(u_model) is np.ndarray
                                           and u_model.shape == (4,)
                                           and u_model.dtype.char == "d")
                 else None)
            msg = None if u is None else path.encode(mav, u, armed, int(time_s * 1e6))
            if msg is not None:
                self.last_speeds_rad_s = path.speeds if armed else [0.0] * 4
                self.compiled_count += 1
                return msg
        self.python_count += 1
        speeds, controls = self.units.speeds_and_controls(u_model)
        msg = self.actuators.encode(mav, int(time_s * 1e6), controls, armed)
        self.last_speeds_rad_s = speeds if armed else [0.0] * 4
        return msg
