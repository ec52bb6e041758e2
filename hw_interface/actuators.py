"""Rotor speed commands <-> MAVLink actuator messages.

Normalisation
-------------
The controller commands rotor speeds ``w`` [rad/s]. On the wire each rotor is
a normalised control ``c = (w - w_min) / (w_max - w_min)`` clipped to [0, 1],
with ``w_min`` / ``w_max`` the vehicle's idle and maximum rotor speeds. The map
is linear in *speed*, not thrust; the receiving side (our SITL plant via
:func:`decode_actuator_command`) inverts it with the same ``w_min`` / ``w_max``.
An autopilot mixer that treats ``c`` as throttle applies its own thrust curve.

Rotor ``i`` is written to output channel ``order[i]``; ``order`` is a
permutation of (0, 1, 2, 3), so channels 0..3 carry the rotors and the rest 0.

Messages
--------
HIL_ACTUATOR_CONTROLS (#93)
    ``controls[0..3]`` = rotor controls in [0, 1], others 0. ``mode`` is
    MAV_MODE_FLAG_SAFETY_ARMED | MAV_MODE_FLAG_CUSTOM_MODE_ENABLED while armed,
    0 (and all controls 0) while disarmed.
SET_ACTUATOR_CONTROL_TARGET (#139), group_mlx 0
    The message defines controls on -1..1 with "throttle for single rotation
    direction motors 0..1"; our rotors spin one way, so ``controls[0..3]`` use
    the same [0, 1] values as above (no remapping). The message has no arming
    field, so by *project convention* ``controls[7]`` (landing gear in the
    standard group-0 mapping, unused on our vehicle) is 1.0 when armed and 0.0
    when disarmed; disarmed also sends rotor controls 0. Group 0 is attitude
    controls on a stock autopilot, so this only works against a pass-through
    mixer or our own SITL plant.
"""

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hw_interface._mavlink import mavlink

__all__ = [
    "ARM_FLAG_CHANNEL",
    "ActuatorOutput",
    "CommandRejected",
    "DEFAULT_ROTOR_ORDER",
    "NUM_ROTORS",
    "controls_to_rotor_speeds",
    "decode_actuator_command",
    "encode_hil_actuator_controls",
    "encode_set_actuator_control_target",
    "rotor_speeds_to_controls",
]

NUM_ROTORS = 4
DEFAULT_ROTOR_ORDER = (0, 1, 2, 3)
ARM_FLAG_CHANNEL = 7
"""SET_ACTUATOR_CONTROL_TARGET channel carrying the arming flag (project convention)."""

_HIL_CONTROLS_LEN = 16
_SET_TARGET_CONTROLS_LEN = 8
_ARMED_MODE = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

MessageKind = Literal["hil_actuator_controls", "set_actuator_control_target"]


class CommandRejected(ValueError):
    """An actuator command that must not be sent (or applied)."""


def _check_speed_range(w_min_rad_s: float, w_max_rad_s: float) -> None:
    if not (np.isfinite(w_min_rad_s) and np.isfinite(w_max_rad_s)):
        raise ValueError(f"w_min/w_max must be finite, got {w_min_rad_s}, {w_max_rad_s}")
    if not 0 <= w_min_rad_s < w_max_rad_s:
        raise ValueError(f"need 0 <= w_min < w_max, got w_min={w_min_rad_s}, w_max={w_max_rad_s}")


def _check_order(order: Sequence[int]) -> tuple[int, ...]:
    order = tuple(int(channel) for channel in order)
    if sorted(order) != list(range(NUM_ROTORS)):
        raise ValueError(f"order must be a permutation of 0..{NUM_ROTORS - 1}, got {order}")
    return order


def _finite_rotor_values(values: Sequence[float], what: str) -> np.ndarray:
    """One finite value per rotor, or CommandRejected naming `what` (e.g. "rotor speed")."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (NUM_ROTORS,):
        raise CommandRejected(f"expected {NUM_ROTORS} {what}s, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CommandRejected(f"non-finite {what} {arr.tolist()}")
    return arr


def _finite_controls(controls: Sequence[float]) -> np.ndarray:
    """Validate rotor controls (channel order) and clip them to [0, 1]."""
    return np.clip(_finite_rotor_values(controls, "actuator control"), 0.0, 1.0)


def rotor_speeds_to_controls(
    rotor_speeds_rad_s: Sequence[float],
    w_min_rad_s: float,
    w_max_rad_s: float,
    order: Sequence[int] = DEFAULT_ROTOR_ORDER,
) -> np.ndarray:
    """Map rotor speeds to normalised controls in output-channel order.

    Parameters
    ----------
    rotor_speeds_rad_s : array_like, shape (4,)
        Commanded speed of each rotor (controller rotor numbering) [rad/s].
    w_min_rad_s, w_max_rad_s : float
        Rotor speed at control 0 and at control 1 [rad/s].
    order : sequence of int
        ``order[i]`` is the output channel of rotor ``i``.

    Returns
    -------
    numpy.ndarray, shape (4,)
        Control of output channels 0..3, clipped to [0, 1].

    Raises
    ------
    CommandRejected
        On a non-finite speed or a wrong shape.
    """
    _check_speed_range(w_min_rad_s, w_max_rad_s)
    order = _check_order(order)
    speeds = _finite_rotor_values(rotor_speeds_rad_s, "rotor speed")
    controls = np.empty(NUM_ROTORS)
    controls[list(order)] = (speeds - w_min_rad_s) / (w_max_rad_s - w_min_rad_s)
    return np.clip(controls, 0.0, 1.0)


def controls_to_rotor_speeds(
    controls: Sequence[float],
    w_min_rad_s: float,
    w_max_rad_s: float,
    order: Sequence[int] = DEFAULT_ROTOR_ORDER,
) -> np.ndarray:
    """Inverse of :func:`rotor_speeds_to_controls` (vehicle side).

    Parameters
    ----------
    controls : array_like, shape (4,)
        Controls of output channels 0..3; clipped to [0, 1] first.
    w_min_rad_s, w_max_rad_s : float
    order : sequence of int

    Returns
    -------
    numpy.ndarray, shape (4,)
        Rotor speeds in controller rotor numbering [rad/s].

    Raises
    ------
    CommandRejected
        On a non-finite control or a wrong shape.
    """
    _check_speed_range(w_min_rad_s, w_max_rad_s)
    order = _check_order(order)
    clipped = _finite_controls(controls)
    return w_min_rad_s + clipped[list(order)] * (w_max_rad_s - w_min_rad_s)


def encode_hil_actuator_controls(
    mav: mavlink.MAVLink, time_usec: int, controls: Sequence[float], armed: bool
) -> mavlink.MAVLink_hil_actuator_controls_message:
    """Build HIL_ACTUATOR_CONTROLS from output-channel controls.

    Parameters
    ----------
    mav : pymavlink MAVLink
        Protocol object of the sending link.
    time_usec : int
        Command time [us]; the caller keeps it strictly increasing
        (:class:`ActuatorOutput` does).
    controls : array_like, shape (4,)
        Controls of channels 0..3; clipped to [0, 1].
    armed : bool
        When False the message says disarmed and every control is 0.

    Raises
    ------
    CommandRejected
        On a non-finite control (checked even when disarmed: it is a bug upstream).
    """
    clipped = _finite_controls(controls)
    wire = np.zeros(_HIL_CONTROLS_LEN)
    if armed:
        wire[:NUM_ROTORS] = clipped
    return mav.hil_actuator_controls_encode(
        time_usec=int(time_usec),
        controls=wire.tolist(),
        mode=_ARMED_MODE if armed else 0,
        flags=0,
    )


def encode_set_actuator_control_target(
    mav: mavlink.MAVLink,
    time_usec: int,
    controls: Sequence[float],
    armed: bool,
    target_system: int,
    target_component: int,
) -> mavlink.MAVLink_set_actuator_control_target_message:
    """Build SET_ACTUATOR_CONTROL_TARGET (group 0) from output-channel controls.

    Same ``controls`` / ``armed`` semantics as :func:`encode_hil_actuator_controls`;
    the arming state goes in ``controls[ARM_FLAG_CHANNEL]`` (see module docstring).

    Parameters
    ----------
    target_system, target_component : int
        Addressee of the command.

    Raises
    ------
    CommandRejected
        On a non-finite control.
    """
    clipped = _finite_controls(controls)
    wire = np.zeros(_SET_TARGET_CONTROLS_LEN)
    if armed:
        wire[:NUM_ROTORS] = clipped
        wire[ARM_FLAG_CHANNEL] = 1.0
    return mav.set_actuator_control_target_encode(
        time_usec=int(time_usec),
        group_mlx=0,
        target_system=target_system,
        target_component=target_component,
        controls=wire.tolist(),
    )


def decode_actuator_command(
    msg: mavlink.MAVLink_message,
    w_min_rad_s: float,
    w_max_rad_s: float,
    order: Sequence[int] = DEFAULT_ROTOR_ORDER,
) -> tuple[np.ndarray, bool]:
    """Recover rotor speeds and arming state from an actuator message (SITL side).

    Parameters
    ----------
    msg : HIL_ACTUATOR_CONTROLS or SET_ACTUATOR_CONTROL_TARGET message
    w_min_rad_s, w_max_rad_s : float
        Must match the sender's values [rad/s].
    order : sequence of int
        Must match the sender's rotor -> channel order.

    Returns
    -------
    rotor_speeds_rad_s : numpy.ndarray, shape (4,)
        Commanded speed per rotor [rad/s]; all 0 when disarmed (rotors stopped).
    armed : bool

    Raises
    ------
    CommandRejected
        On a non-finite control, or SET_ACTUATOR_CONTROL_TARGET with group_mlx != 0.
    TypeError
        For any other message type.
    """
    msg_type = msg.get_type()
    if msg_type == "HIL_ACTUATOR_CONTROLS":
        armed = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    elif msg_type == "SET_ACTUATOR_CONTROL_TARGET":
        if msg.group_mlx != 0:
            raise CommandRejected(f"SET_ACTUATOR_CONTROL_TARGET group_mlx {msg.group_mlx} != 0")
        armed = bool(msg.controls[ARM_FLAG_CHANNEL] >= 0.5)
    else:
        raise TypeError(f"not an actuator command: {msg_type}")
    rotor_speeds_rad_s = controls_to_rotor_speeds(
        msg.controls[:NUM_ROTORS], w_min_rad_s, w_max_rad_s, order
    )
    if not armed:
        return np.zeros(NUM_ROTORS), False
    return rotor_speeds_rad_s, True


@dataclass
class ActuatorOutput:
    """Turns controller rotor speeds into the configured actuator message.

    Guarantees a strictly increasing ``time_usec`` across the messages it builds:
    a repeated or earlier timestamp (clock step, two commands in one
    microsecond) is bumped to last + 1 us, because receivers drop non-increasing
    commands and a stopped command stream is worse than a 1 us error.

    Parameters
    ----------
    w_min_rad_s, w_max_rad_s : float
        Rotor speed at control 0 / 1 [rad/s].
    order : tuple of int
        ``order[i]`` is the output channel of rotor ``i``.
    message : {"hil_actuator_controls", "set_actuator_control_target"}
    target_system, target_component : int
        Addressee, used by SET_ACTUATOR_CONTROL_TARGET only.
    """

    w_min_rad_s: float
    w_max_rad_s: float
    order: tuple[int, ...] = DEFAULT_ROTOR_ORDER
    message: MessageKind = "hil_actuator_controls"
    target_system: int = 1
    target_component: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    _last_time_usec: int | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        _check_speed_range(self.w_min_rad_s, self.w_max_rad_s)
        self.order = _check_order(self.order)
        if self.message not in ("hil_actuator_controls", "set_actuator_control_target"):
            raise ValueError(f"unknown actuator message {self.message!r}")

    def encode(
        self,
        mav: mavlink.MAVLink,
        time_usec: int,
        rotor_speeds_rad_s: Sequence[float],
        armed: bool,
    ) -> mavlink.MAVLink_message:
        """Build the actuator message for one control step.

        Parameters
        ----------
        mav : pymavlink MAVLink
            Protocol object of the sending link (``MavlinkLink.mav``).
        time_usec : int
            Command time [us].
        rotor_speeds_rad_s : array_like, shape (4,)
            Controller rotor speeds [rad/s].
        armed : bool

        Raises
        ------
        CommandRejected
            On any non-finite speed; nothing is built and the time is not consumed.
        """
        controls = rotor_speeds_to_controls(
            rotor_speeds_rad_s, self.w_min_rad_s, self.w_max_rad_s, self.order
        )
        time_usec = int(time_usec)
        if self._last_time_usec is not None and time_usec <= self._last_time_usec:
            time_usec = self._last_time_usec + 1
        if self.message == "hil_actuator_controls":
            msg = encode_hil_actuator_controls(mav, time_usec, controls, armed)
        else:
            msg = encode_set_actuator_control_target(
                mav, time_usec, controls, armed, self.target_system, self.target_component
            )
        self._last_time_usec = time_usec
        return msg
