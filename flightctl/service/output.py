"""The command output: model input u -> rotor speeds -> the configured actuator message.

The one conversion (`flightctl.rotors.RotorUnits`) does the one finiteness check and the
one clip of the command path; `hw_interface.actuators` only checks that what it puts on the
wire is a control in [0, 1].
"""

from __future__ import annotations

from flightctl.rotors import RotorUnits
from hw_interface.actuators import ActuatorOutput


class CommandOutput:
    """Builds the actuator message for a command; remembers the last speeds sent."""

    def __init__(self, units: RotorUnits, actuators: ActuatorOutput):
        self.units = units
        self.actuators = actuators
        self.last_speeds_rad_s: list[float] = [0.0] * 4    # rad/s, as sent (the record's)

    def encode(self, mav, u_model, armed: bool, time_s: float):
        """The message for model inputs `u_model` (4,); disarmed: rotors 0, whatever u.

        Raises flightctl.rotors.NonFiniteCommand for a non-finite u (nothing is built).
        """
        speeds, controls = self.units.speeds_and_controls(u_model)
        msg = self.actuators.encode(mav, int(time_s * 1e6), controls, armed)
        self.last_speeds_rad_s = speeds if armed else [0.0] * 4
        return msg
