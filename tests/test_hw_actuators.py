"""Rotor speed -> actuator message encoding and the vehicle-side decoder."""

import math

import numpy as np
import pytest

from hw_interface._mavlink import mavlink
from hw_interface.actuators import (
    ActuatorOutput,
    CommandRejected,
    decode_actuator_command,
    encode_hil_actuator_controls,
    rotor_speeds_to_controls,
)

W_MIN = 100.0
W_MAX = 1100.0


def _over_the_wire(msg):
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(sender)))


def test_speeds_map_linearly_and_clip():
    controls = rotor_speeds_to_controls([100.0, 600.0, 1100.0, 5000.0], W_MIN, W_MAX)
    np.testing.assert_allclose(controls, [0.0, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(
        rotor_speeds_to_controls([0.0, 350.0, 850.0, -1.0], W_MIN, W_MAX), [0, 0.25, 0.75, 0]
    )


def test_rotor_order_selects_output_channel():
    # rotor i -> channel order[i]
    controls = rotor_speeds_to_controls([100.0, 350.0, 600.0, 850.0], W_MIN, W_MAX, (2, 0, 3, 1))
    np.testing.assert_allclose(controls, [0.25, 0.75, 0.0, 0.5])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_speeds_are_rejected(bad):
    with pytest.raises(CommandRejected, match="non-finite"):
        rotor_speeds_to_controls([500.0, bad, 500.0, 500.0], W_MIN, W_MAX)
    output = ActuatorOutput(W_MIN, W_MAX)
    with pytest.raises(CommandRejected):
        output.encode(mavlink.MAVLink(None), 1, [500.0, 500.0, 500.0, bad], armed=False)


def test_non_finite_controls_are_rejected_even_when_disarmed():
    with pytest.raises(CommandRejected):
        encode_hil_actuator_controls(mavlink.MAVLink(None), 1, [0.1, math.nan, 0.1, 0.1], False)


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="permutation"):
        ActuatorOutput(W_MIN, W_MAX, order=(0, 1, 1, 3))
    with pytest.raises(ValueError, match="w_min"):
        ActuatorOutput(W_MAX, W_MIN)
    with pytest.raises(ValueError, match="unknown actuator message"):
        ActuatorOutput(W_MIN, W_MAX, message="rc_override")
    with pytest.raises(CommandRejected, match="shape"):
        rotor_speeds_to_controls([1.0, 2.0, 3.0], W_MIN, W_MAX)


def test_hil_actuator_controls_armed_sets_mode_bits_and_controls():
    msg = _over_the_wire(
        encode_hil_actuator_controls(mavlink.MAVLink(None), 123, [0.1, 0.2, 1.7, -0.3], True)
    )
    assert msg.get_type() == "HIL_ACTUATOR_CONTROLS"
    assert msg.time_usec == 123
    assert msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    np.testing.assert_allclose(msg.controls[:4], [0.1, 0.2, 1.0, 0.0], atol=1e-7)
    assert list(msg.controls[4:]) == [0.0] * 12


def test_hil_actuator_controls_disarmed_has_no_mode_bits_and_zero_controls():
    msg = _over_the_wire(
        encode_hil_actuator_controls(mavlink.MAVLink(None), 123, [0.5, 0.5, 0.5, 0.5], False)
    )
    assert msg.mode == 0
    assert list(msg.controls) == [0.0] * 16


def test_output_time_is_strictly_monotonic():
    output = ActuatorOutput(W_MIN, W_MAX)
    mav = mavlink.MAVLink(None)
    times = [output.encode(mav, t, [500.0] * 4, True).time_usec for t in (10, 10, 5, 20)]
    assert times == [10, 11, 12, 20]


@pytest.mark.parametrize("message", ["hil_actuator_controls", "set_actuator_control_target"])
def test_decoder_recovers_speeds_and_arming(message):
    order = (1, 2, 3, 0)
    output = ActuatorOutput(W_MIN, W_MAX, order=order, message=message)
    mav = mavlink.MAVLink(None)
    speeds = np.array([150.0, 400.0, 900.0, 1050.0])

    armed_msg = _over_the_wire(output.encode(mav, 1, speeds, armed=True))
    decoded, armed = decode_actuator_command(armed_msg, W_MIN, W_MAX, order)
    assert armed is True
    np.testing.assert_allclose(decoded, speeds, rtol=1e-6)

    disarmed_msg = _over_the_wire(output.encode(mav, 2, speeds, armed=False))
    decoded, armed = decode_actuator_command(disarmed_msg, W_MIN, W_MAX, order)
    assert armed is False
    assert decoded.tolist() == [0.0] * 4


def test_set_actuator_control_target_layout():
    output = ActuatorOutput(W_MIN, W_MAX, message="set_actuator_control_target", target_system=7)
    msg = _over_the_wire(output.encode(mavlink.MAVLink(None), 1, [600.0] * 4, armed=True))
    assert msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET"
    assert (msg.group_mlx, msg.target_system, msg.target_component) == (0, 7, 1)
    np.testing.assert_allclose(msg.controls, [0.5, 0.5, 0.5, 0.5, 0, 0, 0, 1.0])


def test_decoder_rejects_garbage_commands():
    bad = mavlink.MAVLink_hil_actuator_controls_message(
        1, [math.nan] + [0.0] * 15, mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0
    )
    with pytest.raises(CommandRejected, match="non-finite"):
        decode_actuator_command(_over_the_wire(bad), W_MIN, W_MAX)
    other_group = mavlink.MAVLink_set_actuator_control_target_message(1, 2, 1, 1, [0.0] * 8)
    with pytest.raises(CommandRejected, match="group_mlx"):
        decode_actuator_command(_over_the_wire(other_group), W_MIN, W_MAX)
    with pytest.raises(TypeError):
        decode_actuator_command(mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3), W_MIN, W_MAX)
