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

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hw_interface._mavlink import mavlink, pack_frame

__all__ = [
    "ARM_FLAG_CHANNEL",
    "ActuatorCommand",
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


def _rotor_values(values: Sequence[float]) -> list[float]:
    try:
        floats = [float(v) for v in values]
    except (TypeError, ValueError):
        floats = None
    if floats is None or len(floats) != NUM_ROTORS:
        raise CommandRejected(f"expected {NUM_ROTORS} actuator controls, got "
                              f"shape {np.shape(values)}")
    return floats


def _checked_controls(controls: Sequence[float]) -> list[float]:
    """Sender side: every control finite and in [0, 1] (NaN fails the comparison)."""
    values = _rotor_values(controls)
    if not all(0.0 <= c <= 1.0 for c in values):
        raise CommandRejected(f"actuator controls {values} not finite in [0, 1]")
    return values


class ActuatorCommand:
    """HIL_ACTUATOR_CONTROLS or SET_ACTUATOR_CONTROL_TARGET, packed by one preallocated
    `struct.Struct` (`hw_interface._mavlink.pack_frame`) instead of pymavlink's message
    objects: the same bytes (tests/test_hw_actuators.py compares them, signed and
    unsigned), at a fraction of the cost on the service's 50 Hz command path. It has the
    fields of pymavlink's message and what ``MAVLink.send`` and the link use of it
    (``pack``, ``get_msgbuf``, ``get_type``, ``get_msgId``)."""

    __slots__ = ("_kind", "time_usec", "controls", "mode", "flags", "group_mlx",
                 "target_system", "target_component", "_msgbuf")

    def __init__(self, kind: type, time_usec: int, controls: list[float], *, mode: int = 0,
                 target_system: int = 0, target_component: int = 0):
        self._kind = kind
        self.time_usec = time_usec
        self.controls = controls
        self.mode = mode
        self.flags = 0
        self.group_mlx = 0
        self.target_system = target_system
        self.target_component = target_component
        self._msgbuf = b""

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        if force_mavlink1:
            raise ValueError("actuator commands are MAVLink 2 only")
        kind = self._kind
        if kind is _HIL:
            payload = _HIL_PAYLOAD.pack(self.time_usec, self.flags, *self.controls, self.mode)
        else:
            payload = _SET_TARGET_PAYLOAD.pack(self.time_usec, *self.controls, self.group_mlx,
                                               self.target_system, self.target_component)
        self._msgbuf = pack_frame(mav, kind.id, kind.crc_extra, payload)
        return self._msgbuf

    def get_msgbuf(self) -> bytes:
        return self._msgbuf

    def get_type(self) -> str:
        return self._kind.msgname

    def get_msgId(self) -> int:  # noqa: N802  (pymavlink's name)
        return self._kind.id


_HIL = mavlink.MAVLink_hil_actuator_controls_message
_SET_TARGET = mavlink.MAVLink_set_actuator_control_target_message
_HIL_PAYLOAD = struct.Struct(_HIL.unpacker.format)
_HIL_PADDING = [0.0] * (_HIL_CONTROLS_LEN - NUM_ROTORS)
_SET_TARGET_PAYLOAD = struct.Struct(_SET_TARGET.unpacker.format)


def encode_hil_actuator_controls(
    mav: mavlink.MAVLink, time_usec: int, controls: Sequence[float], armed: bool
) -> ActuatorCommand:
    """Build HIL_ACTUATOR_CONTROLS from output-channel controls.

    Parameters
    ----------
    mav : pymavlink MAVLink
        Protocol object of the sending link (unused: the message is packed when sent).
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
    wire = (checked if armed else [0.0] * NUM_ROTORS) + [0.0] * (_HIL_CONTROLS_LEN - NUM_ROTORS)
    return ActuatorCommand(_HIL, int(time_usec), wire, mode=_ARMED_MODE if armed else 0)


def encode_set_actuator_control_target(
    mav: mavlink.MAVLink,
    time_usec: int,
    controls: Sequence[float],
    armed: bool,
    target_system: int,
    target_component: int,
) -> ActuatorCommand:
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
    wire = [0.0] * _SET_TARGET_CONTROLS_LEN
    if armed:
        wire[:NUM_ROTORS] = checked
        wire[ARM_FLAG_CHANNEL] = 1.0
    return ActuatorCommand(_SET_TARGET, int(time_usec), wire, target_system=target_system,
                           target_component=target_component)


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
    channels = np.array(_rotor_values(msg.controls[:NUM_ROTORS]))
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
        self._hil = self.message == "hil_actuator_controls"

    def encode(
        self,
        mav: mavlink.MAVLink,
        time_usec: int,
        controls: Sequence[float],
        armed: bool,
    ) -> ActuatorCommand:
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
        channels = self._channels_of(controls)
        time_usec = int(time_usec)
        last = self._last_time_usec
        if last is not None and time_usec <= last:
            time_usec = last + 1
        msg = self._message(channels, time_usec, armed)
        self._last_time_usec = time_usec
        return msg

    def _channels_of(self, controls: Sequence[float]) -> list[float]:
        """The rotors' controls on their channels, checked (CommandRejected)."""
        rotor = _rotor_values(controls)
        channels = [0.0] * NUM_ROTORS
        for value, channel in zip(rotor, self._channels, strict=True):
            channels[channel] = value
        # the check of `encode_hil_actuator_controls` / `encode_set_actuator_control_target`
        # (same message), made once on the floats above; their wire layout, in `_message`
        if not all(0.0 <= c <= 1.0 for c in channels):
            raise CommandRejected(f"actuator controls {channels} not finite in [0, 1]")
        return channels

    def _message(self, channels: list[float], time_usec: int, armed: bool) -> ActuatorCommand:
        """The configured message of checked channel controls at `time_usec`."""
        if self._hil:
            return ActuatorCommand(_HIL, time_usec,
                                   (channels if armed else [0.0] * NUM_ROTORS) + _HIL_PADDING,
                                   mode=_ARMED_MODE if armed else 0)
        wire = [0.0] * _SET_TARGET_CONTROLS_LEN
        if armed:
            wire[:NUM_ROTORS] = channels
            wire[ARM_FLAG_CHANNEL] = 1.0
        return ActuatorCommand(_SET_TARGET, time_usec, wire, target_system=self.target_system,
                               target_component=self.target_component)
