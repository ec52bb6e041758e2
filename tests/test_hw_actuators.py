"""Rotor units (u <-> rad/s <-> control) and the actuator message encoding / decoder."""

import math

import numpy as np
import pytest

from flightctl.rotors import NonFiniteCommand, RotorUnits
from hw_interface._mavlink import mavlink
from hw_interface.actuators import (
    ActuatorOutput,
    CommandRejected,
    decode_actuator_command,
    encode_hil_actuator_controls,
)

W_MIN = 100.0
W_MAX = 1100.0
UNITS = RotorUnits(W_MIN, W_MAX, 1e6)   # u = w^2 / 1e6


def _over_the_wire(msg):
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(sender)))


def test_input_to_speed_is_the_square_root_and_clips_to_the_speed_range():
    # hand values: u = 0.36 -> 600 rad/s; 5.0 -> sqrt(5e6) = 2236 -> 1100; 0 and -1 -> idle
    w = UNITS.speeds_from_input([0.36, 5.0, 0.0, -1.0])
    np.testing.assert_allclose(w, [600.0, W_MAX, W_MIN, W_MIN])
    np.testing.assert_allclose(UNITS.input_from_speeds([600.0, 1000.0]), [0.36, 1.0])
    assert UNITS.input_min == pytest.approx(0.01) and UNITS.input_max == pytest.approx(1.21)


def test_speed_to_control_is_linear_and_inverted_by_the_vehicle_side():
    c = UNITS.controls_from_speeds([100.0, 350.0, 850.0, 1100.0])
    np.testing.assert_allclose(c, [0.0, 0.25, 0.75, 1.0])
    np.testing.assert_allclose(UNITS.speeds_from_controls(c), [100.0, 350.0, 850.0, 1100.0])
    np.testing.assert_allclose(UNITS.speeds_from_controls([-0.5, 1.5]), [W_MIN, W_MAX])


def test_the_one_pass_command_equals_the_two_conversions_bit_for_bit():
    """`speeds_and_controls` (the service's path) against numpy's `speeds_from_input` then
    `controls_from_speeds`, on random inputs inside and outside the range."""
    rng = np.random.default_rng(3)
    for _ in range(500):
        u = rng.uniform(-0.5, 2.0, 4)
        speeds, controls = UNITS.speeds_and_controls(u)
        ref = UNITS.speeds_from_input(u)
        assert speeds == ref.tolist()
        assert controls == UNITS.controls_from_speeds(ref).tolist()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_commands_are_rejected_not_clipped(bad):
    with pytest.raises(NonFiniteCommand):
        UNITS.speeds_from_input([0.5, bad, 0.5, 0.5])
    with pytest.raises(NonFiniteCommand):
        UNITS.speeds_and_controls([0.5, bad, 0.5, 0.5])
    output = ActuatorOutput()
    with pytest.raises(CommandRejected):
        output.encode(mavlink.MAVLink(None), 1, [0.5, 0.5, 0.5, bad], armed=False)


def test_the_sender_checks_range_instead_of_clipping():
    with pytest.raises(CommandRejected, match=r"\[0, 1\]"):
        encode_hil_actuator_controls(mavlink.MAVLink(None), 1, [0.1, 0.2, 1.7, -0.3], True)
    with pytest.raises(CommandRejected):
        encode_hil_actuator_controls(mavlink.MAVLink(None), 1, [0.1, math.nan, 0.1, 0.1], False)


def test_rotor_order_selects_output_channel():
    # rotor i -> channel order[i]
    msg = _over_the_wire(ActuatorOutput(order=(2, 0, 3, 1)).encode(
        mavlink.MAVLink(None), 1, [0.0, 0.25, 0.5, 0.75], armed=True))
    np.testing.assert_allclose(msg.controls[:4], [0.25, 0.75, 0.0, 0.5])


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="permutation"):
        ActuatorOutput(order=(0, 1, 1, 3))
    with pytest.raises(ValueError, match="unknown actuator message"):
        ActuatorOutput(message="rc_override")
    with pytest.raises(CommandRejected, match="shape"):
        ActuatorOutput().encode(mavlink.MAVLink(None), 1, [0.1, 0.2, 0.3], True)


def test_hil_actuator_controls_armed_sets_mode_bits_and_controls():
    msg = _over_the_wire(
        encode_hil_actuator_controls(mavlink.MAVLink(None), 123, [0.1, 0.2, 1.0, 0.0], True)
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
    output = ActuatorOutput()
    mav = mavlink.MAVLink(None)
    times = [output.encode(mav, t, [0.5] * 4, True).time_usec for t in (10, 10, 5, 20)]
    assert times == [10, 11, 12, 20]


@pytest.mark.parametrize("message", ["hil_actuator_controls", "set_actuator_control_target"])
def test_decoder_recovers_speeds_and_arming(message):
    order = (1, 2, 3, 0)
    output = ActuatorOutput(order=order, message=message)
    mav = mavlink.MAVLink(None)
    speeds = np.array([150.0, 400.0, 900.0, 1050.0])
    controls = UNITS.controls_from_speeds(speeds)

    armed_msg = _over_the_wire(output.encode(mav, 1, controls, armed=True))
    decoded, armed = decode_actuator_command(armed_msg, order)
    assert armed is True
    np.testing.assert_allclose(UNITS.speeds_from_controls(decoded), speeds, rtol=1e-6)

    disarmed_msg = _over_the_wire(output.encode(mav, 2, controls, armed=False))
    decoded, armed = decode_actuator_command(disarmed_msg, order)
    assert armed is False


def test_set_actuator_control_target_layout():
    output = ActuatorOutput(message="set_actuator_control_target", target_system=7)
    msg = _over_the_wire(output.encode(mavlink.MAVLink(None), 1, [0.5] * 4, armed=True))
    assert msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET"
    assert (msg.group_mlx, msg.target_system, msg.target_component) == (0, 7, 1)
    np.testing.assert_allclose(msg.controls, [0.5, 0.5, 0.5, 0.5, 0, 0, 0, 1.0])


def test_decoder_rejects_garbage_commands():
    bad = mavlink.MAVLink_hil_actuator_controls_message(
        1, [math.nan] + [0.0] * 15, mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0
    )
    with pytest.raises(CommandRejected, match="non-finite"):
        decode_actuator_command(_over_the_wire(bad))
    other_group = mavlink.MAVLink_set_actuator_control_target_message(1, 2, 1, 1, [0.0] * 8)
    with pytest.raises(CommandRejected, match="group_mlx"):
        decode_actuator_command(_over_the_wire(other_group))
    with pytest.raises(TypeError):
        decode_actuator_command(mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3))


# -- the struct packer against pymavlink --------------------------------------------------


def _protocol(signed: bool, seq: int = 17):
    """A sender as the service's link has one: its ids, a sequence number and (signed) a
    key, link id and timestamp."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    mav.seq = seq
    if signed:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.link_id = 3
        mav.signing.timestamp = 123_456_789_012
        mav.signing.sign_outgoing = True
    return mav


def _pymavlink_twin(msg):
    """The same message built by pymavlink's own encoder."""
    if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
        return mavlink.MAVLink_hil_actuator_controls_message(msg.time_usec, list(msg.controls),
                                                           msg.mode, msg.flags)
    return mavlink.MAVLink_set_actuator_control_target_message(
        msg.time_usec, msg.group_mlx, msg.target_system, msg.target_component,
        list(msg.controls))


@pytest.mark.parametrize("signed", [False, True])
@pytest.mark.parametrize("message", ["hil_actuator_controls", "set_actuator_control_target"])
@pytest.mark.parametrize("armed", [True, False])
def test_the_struct_packer_makes_pymavlink_s_bytes_and_pymavlink_decodes_them(signed, message,
                                                                             armed):
    controls = [0.0, 0.123456789, 1.0, 0.75]         # a zero, a float32 rounding, the ends
    msg = ActuatorOutput(message=message, target_system=7).encode(None, 1_234_567_890_123,
                                                                  controls, armed)
    ours, theirs = _protocol(signed), _protocol(signed)
    packed = msg.pack(ours)
    assert packed == _pymavlink_twin(msg).pack(theirs)             # byte for byte
    assert ours.signing.timestamp == theirs.signing.timestamp     # advanced alike
    assert msg.get_msgbuf() == packed
    receiver = mavlink.MAVLink(None)
    if signed:     # a receiver with the key checks the signature
        receiver.signing.secret_key = bytes(range(32))
        receiver.signing.allow_unsigned_callback = lambda *_: False
    decoded = receiver.decode(bytearray(packed))
    assert decoded.get_type() == msg.get_type() and decoded.get_srcComponent() == 191
    assert decoded.get_seq() == 17 and decoded.time_usec == 1_234_567_890_123
    assert getattr(decoded, "_signed", False) is signed
    n = 16 if message == "hil_actuator_controls" else 8
    expected = [float(np.float32(c)) for c in controls] if armed else [0.0] * 4
    assert decoded.controls[:4] == expected and len(decoded.controls) == n
    got, armed_back = decode_actuator_command(decoded)
    assert armed_back is armed


def test_the_struct_packed_command_goes_out_through_the_link_with_its_sequence():
    """Sent twice by pymavlink's `MAVLink.send` (as `MavlinkLink.send` does): the sequence
    number advances as for pymavlink's own messages."""
    class Capture:
        def __init__(self):
            self.frames = []

        def write(self, data):
            self.frames.append(bytes(data))
    mav = mavlink.MAVLink(Capture(), srcSystem=1, srcComponent=191)
    out = ActuatorOutput()
    for k in range(2):
        mav.send(out.encode(mav, 1000 + k, [0.5] * 4, True))
    seqs = [mavlink.MAVLink(None).decode(bytearray(f)).get_seq() for f in mav.file.frames]
    assert seqs == [0, 1]


@pytest.mark.parametrize("message", ["hil_actuator_controls", "set_actuator_control_target"])
def test_the_output_builds_what_the_encoders_build_and_refuses_alike(message):
    """`ActuatorOutput.encode` checks and lays out the channels itself: the same fields as
    the module's encoder of the permuted controls, the same refusal (time not consumed)."""
    from hw_interface.actuators import encode_set_actuator_control_target

    rng = np.random.default_rng(5)
    order = (2, 0, 3, 1)
    out = ActuatorOutput(order=order, message=message, target_system=7, target_component=3)
    for k in range(200):
        controls = rng.uniform(0.0, 1.0, 4).tolist()
        armed = bool(k % 3)
        channels = [0.0] * 4
        for value, channel in zip(controls, order, strict=True):
            channels[channel] = value
        ours = out.encode(None, 1000 + k, controls, armed)
        if message == "hil_actuator_controls":
            theirs = encode_hil_actuator_controls(None, 1000 + k, channels, armed)
        else:
            theirs = encode_set_actuator_control_target(None, 1000 + k, channels, armed, 7, 3)
        assert _pymavlink_twin(ours).pack(_protocol(False)) == _pymavlink_twin(theirs).pack(
            _protocol(False))
    for bad in (1.5, -0.1, math.nan):
        with pytest.raises(CommandRejected) as ours_exc:
            out.encode(None, 5000, [0.5, bad, 0.5, 0.5], True)
        with pytest.raises(CommandRejected) as theirs_exc:
            # rotor 1 is channel 0
            encode_hil_actuator_controls(None, 5000, [bad, 0.5, 0.5, 0.5], True)
        assert str(ours_exc.value) == str(theirs_exc.value)
    assert out.encode(None, 1000, [0.5] * 4, True).time_usec == 1200   # last 1199, + 1


def test_the_unsigned_fast_packer_makes_pymavlink_s_bytes_on_random_commands():
    """`pack_frame`'s unsigned path (the CRC accumulated over header and payload) against
    pymavlink's own pack: random senders, sequence numbers, commands with zeros and ones at
    the ends (MAVLink 2 drops trailing zero bytes), armed and not; an all-zero payload."""
    import random

    from hw_interface._mavlink import pack_frame
    from hw_interface.actuators import ActuatorOutput

    rng = random.Random(1)
    outputs = (ActuatorOutput(), ActuatorOutput(message="set_actuator_control_target",
                                                target_system=3))
    for _ in range(500):
        system, component, seq = rng.randint(1, 255), rng.randint(1, 255), rng.randint(0, 255)
        controls = [rng.choice([0.0, rng.random(), 1.0]) for _ in range(4)]
        armed = rng.random() < 0.7
        for out in outputs:
            ours, theirs = (mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
                            for _ in range(2))
            ours.seq = theirs.seq = seq
            msg = out.encode(ours, rng.randint(1, 2**50), controls, armed)
            if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
                twin = mavlink.MAVLink_hil_actuator_controls_message(
                    msg.time_usec, msg.controls, msg.mode, msg.flags)
            else:
                twin = mavlink.MAVLink_set_actuator_control_target_message(
                    msg.time_usec, msg.group_mlx, msg.target_system, msg.target_component,
                    msg.controls)
            assert msg.pack(ours) == twin.pack(theirs)
    heartbeat = mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0)
    assert pack_frame(mavlink.MAVLink(None), 0, heartbeat.crc_extra, bytes(9)) == \
        heartbeat.pack(mavlink.MAVLink(None))
