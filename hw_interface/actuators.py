"""Normalised rotor controls <-> MAVLink actuator messages.

The wire carries one normalised control per rotor, ``c`` in [0, 1]. What ``c`` means in
rotor speed (``c = (w - w_min) / (w_max - w_min)``, linear in speed, not thrust) is the
vehicle's business and lives in one place, ``flightctl.rotors.RotorUnits``, used by the
service and the SITL vehicle alike. An autopilot mixer that treats ``c`` as throttle
applies its own thrust curve.

Rotor ``i`` is written to output channel ``order[i]``; ``order`` is a
permutation of (0, 1, 2, 3), so channels 0..3 carry the rotors and the rest 0.

The sender checks, it does not clip: a control outside [0, 1] or not finite is a bug
upstream (the command path clips once, in ``RotorUnits.speeds_from_input``) and raises
CommandRejected before anything is built. The receiver clips to [0, 1] (float32 rounding).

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
    "decode_actuator_command",
    "encode_hil_actuator_controls",
    "encode_set_actuator_control_target",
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


def _check_order(order: Sequence[int]) -> tuple[int, ...]:
    order = tuple(int(channel) for channel in order)
    if sorted(order) != list(range(NUM_ROTORS)):
        raise ValueError(f"order must be a permutation of 0..{NUM_ROTORS - 1}, got {order}")
    return order


def _rotor_values(values: Sequence[float]) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.shape != (NUM_ROTORS,):
        raise CommandRejected(f"expected {NUM_ROTORS} actuator controls, got shape {arr.shape}")
    return arr


def _checked_controls(controls: Sequence[float]) -> np.ndarray:
    """Sender side: every control finite and in [0, 1] (NaN fails the comparison)."""
    arr = _rotor_values(controls)
    if not np.all((arr >= 0.0) & (arr <= 1.0)):
        raise CommandRejected(f"actuator controls {arr.tolist()} not finite in [0, 1]")
    return arr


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
        Controls of channels 0..3, each in [0, 1].
    armed : bool
        When False the message says disarmed and every control is 0.

    Raises
    ------
    CommandRejected
        On a control not finite in [0, 1] (checked even when disarmed: a bug upstream).
    """
    checked = _checked_controls(controls)
    wire = np.zeros(_HIL_CONTROLS_LEN)
    if armed:
        wire[:NUM_ROTORS] = checked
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
        On a control not finite in [0, 1].
    """
    checked = _checked_controls(controls)
    wire = np.zeros(_SET_TARGET_CONTROLS_LEN)
    if armed:
        wire[:NUM_ROTORS] = checked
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
    order: Sequence[int] = DEFAULT_ROTOR_ORDER,
) -> tuple[np.ndarray, bool]:
    """Recover rotor controls and arming state from an actuator message (SITL side).

    Parameters
    ----------
    msg : HIL_ACTUATOR_CONTROLS or SET_ACTUATOR_CONTROL_TARGET message
    order : sequence of int
        Must match the sender's rotor -> channel order.

    Returns
    -------
    controls : numpy.ndarray, shape (4,)
        Control per rotor (rotor numbering), clipped to [0, 1]; meaningless when disarmed
        (the rotors are stopped, not idling).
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
    channels = _rotor_values(msg.controls[:NUM_ROTORS])
    if not np.all(np.isfinite(channels)):
        raise CommandRejected(f"non-finite actuator control {channels.tolist()}")
    return np.clip(channels[list(_check_order(order))], 0.0, 1.0), armed


@dataclass
class ActuatorOutput:
    """Turns rotor controls into the configured actuator message.

    Guarantees a strictly increasing ``time_usec`` across the messages it builds:
    a repeated or earlier timestamp (clock step, two commands in one
    microsecond) is bumped to last + 1 us, because receivers drop non-increasing
    commands and a stopped command stream is worse than a 1 us error.

    Parameters
    ----------
    order : tuple of int
        ``order[i]`` is the output channel of rotor ``i``.
    message : {"hil_actuator_controls", "set_actuator_control_target"}
    target_system, target_component : int
        Addressee, used by SET_ACTUATOR_CONTROL_TARGET only.
    """

    order: tuple[int, ...] = DEFAULT_ROTOR_ORDER
    message: MessageKind = "hil_actuator_controls"
    target_system: int = 1
    target_component: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    _last_time_usec: int | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.order = _check_order(self.order)
        self._channels = list(self.order)
        if self.message not in ("hil_actuator_controls", "set_actuator_control_target"):
            raise ValueError(f"unknown actuator message {self.message!r}")

    def encode(
        self,
        mav: mavlink.MAVLink,
        time_usec: int,
        controls: Sequence[float],
        armed: bool,
    ) -> mavlink.MAVLink_message:
        """Build the actuator message for one control step.

        Parameters
        ----------
        mav : pymavlink MAVLink
            Protocol object of the sending link (``MavlinkLink.mav``).
        time_usec : int
            Command time [us].
        controls : array_like, shape (4,)
            Control per rotor (rotor numbering), each in [0, 1].
        armed : bool

        Raises
        ------
        CommandRejected
            On a control not finite in [0, 1]; nothing is built and the time is not
            consumed.
        """
        rotor = _rotor_values(controls)
        channels = np.empty(NUM_ROTORS)
        channels[self._channels] = rotor
        time_usec = int(time_usec)
        if self._last_time_usec is not None and time_usec <= self._last_time_usec:
            time_usec = self._last_time_usec + 1
        if self.message == "hil_actuator_controls":
            msg = encode_hil_actuator_controls(mav, time_usec, channels, armed)
        else:
            msg = encode_set_actuator_control_target(
                mav, time_usec, channels, armed, self.target_system, self.target_component
            )
        self._last_time_usec = time_usec
        return msg
