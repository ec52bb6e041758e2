"""ODOMETRY decoding, validation and encoding.

Messages go through real MAVLink 2 packing and parsing, so float32 rounding and
header fields (source system) are what the service will actually see.
"""

import math

import numpy as np
import pytest

from hw_interface._mavlink import mavlink
from hw_interface.odometry import (
    OdometryFilter,
    Plausibility,
    Rejected,
    RejectReason,
    StateEstimate,
    decode_odometry,
    encode_odometry,
)

VEHICLE_SYSTEM_ID = 1
SQRT_HALF = math.sqrt(0.5)
# Yaw +90 deg about NED down: nose points east.
Q_NED_FRD_FACING_EAST = [SQRT_HALF, 0.0, 0.0, SQRT_HALF]
UNKNOWN_COV = [math.nan] + [0.0] * 20
LIMITS = Plausibility((-60.0, -60.0, -11.0), (60.0, 60.0, 60.0), 25.0, 35.0, 0.5)


def _over_the_wire(msg, src_system=VEHICLE_SYSTEM_ID):
    sender = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=1)
    receiver = mavlink.MAVLink(None)
    return receiver.decode(bytearray(msg.pack(sender)))


def _odometry(
    time_usec=1_000_000,
    frame_id=mavlink.MAV_FRAME_LOCAL_NED,
    child_frame_id=mavlink.MAV_FRAME_BODY_FRD,
    pos_ned=(0.0, 0.0, 0.0),
    q=(1.0, 0.0, 0.0, 0.0),
    vel=(0.0, 0.0, 0.0),
    rates_frd=(0.0, 0.0, 0.0),
    reset_counter=0,
    src_system=VEHICLE_SYSTEM_ID,
):
    msg = mavlink.MAVLink_odometry_message(
        time_usec,
        frame_id,
        child_frame_id,
        *pos_ned,
        list(q),
        *vel,
        *rates_frd,
        UNKNOWN_COV,
        UNKNOWN_COV,
        reset_counter,
        mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN,
        0,
    )
    return _over_the_wire(msg, src_system)


def _state(decoded) -> np.ndarray:
    assert isinstance(decoded, StateEstimate), decoded
    return decoded.x


def test_hand_built_message_decodes_to_known_enu_flu_state():
    decoded = decode_odometry(
        _odometry(
            time_usec=2_500_000,
            pos_ned=(1.0, 2.0, -3.0),
            q=Q_NED_FRD_FACING_EAST,
            vel=(2.0, 0.0, 0.0),  # forward, in FRD
            rates_frd=(0.1, 0.2, 0.5),
            reset_counter=7,
        )
    )
    x = _state(decoded)
    assert decoded.time_s == pytest.approx(2.5)
    assert decoded.reset_counter == 7
    np.testing.assert_allclose(x[0:3], [2.0, 1.0, 3.0], atol=1e-6)  # east, north, up
    np.testing.assert_allclose(x[3:6], [2.0, 0.0, 0.0], atol=1e-6)  # flying east
    assert min(abs(x[6:10] - [1, 0, 0, 0]).max(), abs(x[6:10] + [1, 0, 0, 0]).max()) < 1e-6
    np.testing.assert_allclose(x[10:13], [0.1, -0.2, -0.5], atol=1e-6)


def test_body_and_local_velocity_give_the_same_world_velocity():
    body = decode_odometry(
        _odometry(q=Q_NED_FRD_FACING_EAST, vel=(3.0, 1.0, -0.5))  # fwd, right, down in FRD
    )
    local = decode_odometry(
        _odometry(
            q=Q_NED_FRD_FACING_EAST,
            child_frame_id=mavlink.MAV_FRAME_LOCAL_NED,
            vel=(-1.0, 3.0, -0.5),  # right of an east-facing nose is south
        )
    )
    np.testing.assert_allclose(_state(body)[3:6], [3.0, -1.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(_state(local)[3:6], _state(body)[3:6], atol=1e-6)


@pytest.mark.parametrize("velocity_frame", ["body", "local"])
def test_encode_then_decode_round_trips(velocity_frame):
    rng = np.random.default_rng(5)
    q = rng.normal(size=4)
    x = np.concatenate([rng.normal(size=6) * 10, q / np.linalg.norm(q), rng.normal(size=3)])
    msg = encode_odometry(mavlink.MAVLink(None), 12.345678, x, velocity_frame, reset_counter=3)
    wire = _over_the_wire(msg)
    expected_child = {"body": mavlink.MAV_FRAME_BODY_FRD, "local": mavlink.MAV_FRAME_LOCAL_NED}
    assert wire.child_frame_id == expected_child[velocity_frame]
    decoded = decode_odometry(wire)
    assert decoded.time_s == pytest.approx(12.345678, abs=1e-6)
    assert decoded.reset_counter == 3
    x_back = _state(decoded)
    np.testing.assert_allclose(x_back[:6], x[:6], atol=1e-4)  # float32 on the wire
    assert min(abs(x_back[6:10] - x[6:10]).max(), abs(x_back[6:10] + x[6:10]).max()) < 1e-6
    np.testing.assert_allclose(x_back[10:], x[10:], atol=1e-6)


def test_encode_rejects_bad_input():
    mav = mavlink.MAVLink(None)
    good = np.r_[np.zeros(6), 1.0, np.zeros(6)]
    with pytest.raises(ValueError, match="shape"):
        encode_odometry(mav, 0.0, np.zeros(12))
    with pytest.raises(ValueError, match="finite"):
        encode_odometry(mav, 0.0, np.r_[math.nan, good[1:]])
    with pytest.raises(ValueError, match="velocity_frame"):
        encode_odometry(mav, 0.0, good, velocity_frame="world")
    with pytest.raises(ValueError, match="non-zero"):
        encode_odometry(mav, 0.0, np.zeros(13))
    with pytest.raises(ValueError, match="reset_counter"):
        encode_odometry(mav, 0.0, good, reset_counter=256)


def test_slightly_off_quaternion_is_renormalised():
    decoded = decode_odometry(_odometry(q=(1.005, 0.0, 0.0, 0.0)))
    assert np.linalg.norm(_state(decoded)[6:10]) == pytest.approx(1.0, abs=1e-12)


def test_state_estimate_is_immutable():
    decoded = decode_odometry(_odometry())
    with pytest.raises(ValueError):
        decoded.x[0] = 1.0
    with pytest.raises(AttributeError):
        decoded.time_s = 0.0


@pytest.mark.parametrize(
    "kwargs, reason",
    [
        ({"frame_id": mavlink.MAV_FRAME_LOCAL_ENU}, RejectReason.WRONG_FRAME),
        ({"frame_id": mavlink.MAV_FRAME_BODY_FRD}, RejectReason.WRONG_FRAME),
        ({"child_frame_id": mavlink.MAV_FRAME_LOCAL_FRD}, RejectReason.WRONG_FRAME),
        ({"pos_ned": (math.inf, 0.0, 0.0)}, RejectReason.NON_FINITE),
        ({"vel": (0.0, math.nan, 0.0)}, RejectReason.NON_FINITE),
        ({"q": (math.nan, 0.0, 0.0, 0.0)}, RejectReason.NON_FINITE),
        ({"rates_frd": (0.0, 0.0, -math.inf)}, RejectReason.NON_FINITE),
        ({"q": (2.0, 0.0, 0.0, 0.0)}, RejectReason.BAD_QUATERNION),
        ({"q": (0.0, 0.0, 0.0, 0.0)}, RejectReason.BAD_QUATERNION),
    ],
)
def test_stateless_rejections(kwargs, reason):
    result = decode_odometry(_odometry(**kwargs))
    assert isinstance(result, Rejected)
    assert result.reason is reason
    assert result.detail


def test_quaternion_tolerance_is_configurable():
    msg = _odometry(q=(1.05, 0.0, 0.0, 0.0))
    assert decode_odometry(msg).reason is RejectReason.BAD_QUATERNION
    assert isinstance(decode_odometry(msg, quaternion_tolerance=0.1), StateEstimate)


def test_filter_triggers_and_counts_every_reason():
    gate = OdometryFilter(vehicle_system_id=VEHICLE_SYSTEM_ID, plausibility=LIMITS)
    stream = [
        (_odometry(time_usec=1_000), None),
        (_odometry(time_usec=2_000, src_system=42), RejectReason.WRONG_SYSTEM),
        (
            _odometry(time_usec=2_000, frame_id=mavlink.MAV_FRAME_LOCAL_ENU),
            RejectReason.WRONG_FRAME,
        ),
        (_odometry(time_usec=2_000, vel=(math.nan, 0, 0)), RejectReason.NON_FINITE),
        (_odometry(time_usec=2_000, q=(0.5, 0, 0, 0)), RejectReason.BAD_QUATERNION),
        (_odometry(time_usec=1_000), RejectReason.TIME_BACKWARDS),  # equal
        (_odometry(time_usec=999), RejectReason.TIME_BACKWARDS),  # older
        (_odometry(time_usec=2_000), None),
        (_odometry(time_usec=3_000, pos_ned=(0, 0, -1e30)), RejectReason.IMPLAUSIBLE),
        (_odometry(time_usec=3_000, vel=(30, 0, 0)), RejectReason.IMPLAUSIBLE),
        (_odometry(time_usec=3_000, rates_frd=(0, 0, 40)), RejectReason.IMPLAUSIBLE),
        (_odometry(time_usec=4_000, reset_counter=1), None),  # a reset: new time base
        (_odometry(time_usec=5_000, reset_counter=1), None),
    ]
    for msg, expected in stream:
        result = gate.process(msg)
        if expected is None:
            assert isinstance(result, StateEstimate), result
        else:
            assert isinstance(result, Rejected) and result.reason is expected, result

    assert gate.accepted_count == 4
    assert gate.last_accepted_time_s == pytest.approx(5e-3)
    assert gate.reject_counts == {
        RejectReason.WRONG_SYSTEM: 1,
        RejectReason.WRONG_FRAME: 1,
        RejectReason.NON_FINITE: 1,
        RejectReason.BAD_QUATERNION: 1,
        RejectReason.IMPLAUSIBLE: 3,
        RejectReason.TIME_BACKWARDS: 2,
        RejectReason.TIME_JUMP: 0,
        RejectReason.RESET_UNCONFIRMED: 0,
    }
    assert gate.new_time_bases == 1


def test_rejected_messages_do_not_advance_the_time_gate():
    gate = OdometryFilter(vehicle_system_id=VEHICLE_SYSTEM_ID)
    assert gate.last_accepted_time_s is None
    assert isinstance(gate.process(_odometry(time_usec=1_000)), StateEstimate)
    # A far-future message from the wrong system must not lock out the real stream.
    gate.process(_odometry(time_usec=10**12, src_system=2))
    gate.process(_odometry(time_usec=10**12, q=(3.0, 0, 0, 0)))
    assert isinstance(gate.process(_odometry(time_usec=2_000)), StateEstimate)


def test_filter_refuses_other_message_types_and_bad_config():
    gate = OdometryFilter(vehicle_system_id=VEHICLE_SYSTEM_ID)
    heartbeat = mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3)
    with pytest.raises(TypeError, match="ODOMETRY"):
        gate.process(heartbeat)
    with pytest.raises(ValueError, match="vehicle_system_id"):
        OdometryFilter(vehicle_system_id=0)
    with pytest.raises(ValueError, match="quaternion_tolerance"):
        OdometryFilter(vehicle_system_id=1, quaternion_tolerance=0.0)


def _gate():
    return OdometryFilter(vehicle_system_id=VEHICLE_SYSTEM_ID, plausibility=LIMITS)


@pytest.mark.parametrize("value", [1e30, 3.4028235e38])
def test_absurd_finite_values_are_implausible_and_move_nothing(value):
    # probe 1: finite but absurd values (|r| = 1e30, f32 max) never reach the controller
    gate = _gate()
    assert isinstance(gate.process(_odometry(time_usec=1_000), 0.0), StateEstimate)
    for kw in ({"pos_ned": (value, 0, 0)}, {"vel": (0, value, 0)},
               {"rates_frd": (value, 0, 0)}):
        result = gate.process(_odometry(time_usec=10**15, **kw), 0.001)
        assert isinstance(result, Rejected) and result.reason is RejectReason.IMPLAUSIBLE
    assert gate.last_accepted_time_s == pytest.approx(1e-3)
    assert isinstance(gate.process(_odometry(time_usec=2_000), 0.002), StateEstimate)


def test_a_far_future_stamp_is_rejected_and_does_not_lock_the_vehicle_out():
    # probe 3: one spoofed ODOMETRY as the vehicle with time_usec = 2^62
    gate = _gate()
    assert isinstance(gate.process(_odometry(time_usec=1_000_000), 10.0), StateEstimate)
    spoof = gate.process(_odometry(time_usec=2**62), 10.005)
    assert isinstance(spoof, Rejected) and spoof.reason is RejectReason.TIME_JUMP
    for i in range(1, 50):                                   # the real stream carries on
        result = gate.process(_odometry(time_usec=1_000_000 + i * 10_000), 10.0 + i * 0.01)
        assert isinstance(result, StateEstimate) and not result.new_time_base, result


def test_a_spoofed_first_stamp_is_outlived_by_the_real_stream():
    # the spoof arrives before any genuine estimate: nothing to compare it with, so it is
    # accepted, but the real stream becomes the time base again after REANCHOR_SPAN_S
    gate = _gate()
    assert isinstance(gate.process(_odometry(time_usec=2**62), 0.0), StateEstimate)
    results = [gate.process(_odometry(time_usec=1_000_000 + i * 10_000), 0.01 * (i + 1))
               for i in range(80)]
    first_ok = next(i for i, r in enumerate(results) if isinstance(r, StateEstimate))
    assert results[first_ok].new_time_base
    assert 0.5 <= 0.01 * first_ok <= 0.6
    assert all(isinstance(r, StateEstimate) for r in results[first_ok:])
    assert all(r.reason is RejectReason.TIME_BACKWARDS for r in results[:first_ok])


def test_an_estimator_restart_is_a_new_time_base_not_a_lockout():
    # probe 4: the estimator restarts, time near 0 and reset_counter + 1
    gate = _gate()
    for i in range(10):
        assert isinstance(gate.process(_odometry(time_usec=5_000_000 + i * 10_000),
                                       1.0 + 0.01 * i), StateEstimate)
    # the new counter's stream, alone for RESET_CONFIRM_S (0.035 s, 3 messages), is the
    # new time base: held until then, then taken from the confirming message on
    results = [gate.process(_odometry(time_usec=1_000 + i * 10_000, reset_counter=1),
                            1.1 + 0.0101 * i) for i in range(7)]
    assert [isinstance(r, StateEstimate) for r in results] == [False] * 4 + [True] * 3
    assert all(r.reason is RejectReason.RESET_UNCONFIRMED for r in results[:4])
    assert results[4].new_time_base and not results[5].new_time_base
    gate.process(_odometry(time_usec=2_000_000, reset_counter=1), 3.1)
    # a restart that forgets to count its reset is re-anchored after REANCHOR_SPAN_S
    results = [gate.process(_odometry(time_usec=2_000 + i * 10_000, reset_counter=1),
                            3.2 + 0.01 * i) for i in range(70)]
    assert any(isinstance(r, StateEstimate) and r.new_time_base for r in results)
    assert isinstance(results[-1], StateEstimate)


def test_spoofed_resets_between_genuine_messages_never_become_the_time_base():
    # the reset-flood probe (docs/results/faults/reset-flood-probe): on an unsigned link a
    # sender of system 1 with another reset_counter, 1 kHz between the vehicle's 100 Hz
    # stream; accepted at once, each flip was a reset and the SITL flight crashed
    gate = _gate()
    spoofed = 0
    for i in range(200):                            # 2 s
        now = 1.0 + 0.01 * i
        genuine = gate.process(_odometry(time_usec=5_000_000 + i * 10_000), now)
        assert isinstance(genuine, StateEstimate) and not (i and genuine.new_time_base)
        for j in range(1, 10):
            r = gate.process(_odometry(time_usec=1_000 + (10 * i + j) * 1_000,
                                       reset_counter=1, pos_ned=(3.0, 0, -1.0)),
                             now + 0.001 * j)
            assert r.reason is RejectReason.RESET_UNCONFIRMED, r
            spoofed += 1
    assert gate.new_time_bases == 0 and gate.last_accepted_time_s == pytest.approx(6.99)
    assert gate.reject_counts[RejectReason.RESET_UNCONFIRMED] == spoofed
    # the genuine stream stops (a real reset): the new counter is confirmed
    results = [gate.process(_odometry(time_usec=10_000 + i * 10_000, reset_counter=1),
                            3.0 + 0.0101 * i) for i in range(7)]
    assert [isinstance(r, StateEstimate) for r in results] == [False] * 4 + [True] * 3
    assert results[4].new_time_base and not results[5].new_time_base


def test_the_reset_counter_read_from_a_packet_is_pymavlinks():
    # the link reads it from the bytes of superseded packets (`packet_reset_counter`);
    # MAVLink 2 drops trailing zero bytes, so counter 0 may not be on the wire at all
    from hw_interface.odometry import packet_reset_counter
    rng = np.random.default_rng(3)
    for counter, estimator_type, quality in [(0, 0, 0), (0, 1, 0), (0, 0, -1), (7, 0, 0),
                                             (255, 0, 0), (1, 6, 100)] + [
            tuple(int(v) for v in rng.integers(0, 128, 3)) for _ in range(20)]:
        mav = mavlink.MAVLink(None)
        msg = mav.odometry_encode(1, 1, 2, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0,
                                  [float("nan")] + [0] * 20, [0] * 21, counter,
                                  estimator_type, quality)
        packet = bytes(msg.pack(mav))
        decoded = mavlink.MAVLink(None).parse_char(bytearray(packet))
        assert packet_reset_counter(packet) == decoded.reset_counter == counter


def test_interleaved_streams_are_counted_and_a_reset_alone_is_not():
    gate = _gate()
    for i in range(10):
        now = 1.0 + 0.01 * i
        assert isinstance(gate.process(_odometry(time_usec=5_000_000 + i * 10_000), now),
                          StateEstimate)
        gate.process(_odometry(time_usec=1_000 + i * 10_000, reset_counter=1), now + 0.005)
    assert gate.interleaved_resets == 9          # each genuine one after a spoofed one
    for i in range(6):                           # then the old stream stops: a real reset
        gate.process(_odometry(time_usec=200_000 + i * 10_000, reset_counter=1),
                     2.0 + 0.01 * i)
    assert gate.new_time_bases == 1 and gate.interleaved_resets == 9


def test_an_implausible_reset_is_rejected_before_it_moves_the_time_base():
    gate = _gate()
    gate.process(_odometry(time_usec=1_000_000), 0.0)
    bad = gate.process(_odometry(time_usec=10, reset_counter=3, pos_ned=(1e6, 0, 0)), 0.01)
    assert bad.reason is RejectReason.IMPLAUSIBLE
    assert isinstance(gate.process(_odometry(time_usec=1_010_000), 0.02), StateEstimate)


def test_a_message_read_late_does_not_make_the_next_prompt_one_a_time_jump():
    # the vehicle sends every 10 ms; one message waits 0.8 s in the socket (a stalled
    # reader), the next is read at once: its stamp is 0.8 s "ahead" of the elapsed read
    # time, but not ahead of what the least delayed messages showed
    gate = _gate()
    for i in range(5):
        assert isinstance(gate.process(_odometry(time_usec=1_000_000 + i * 10_000),
                                       10.0 + i * 0.01), StateEstimate)
    late = gate.process(_odometry(time_usec=1_050_000), 10.05 + 0.8)
    prompt = gate.process(_odometry(time_usec=1_860_000), 10.86)
    assert isinstance(late, StateEstimate) and isinstance(prompt, StateEstimate), prompt
    # while a stamp 0.6 s ahead of any accepted one is not
    jump = gate.process(_odometry(time_usec=2_470_000), 10.87)
    assert isinstance(jump, Rejected) and jump.reason is RejectReason.TIME_JUMP


def _frames_route(msg):
    """The state of an ODOMETRY by the general routines of `frames` (the second route)."""
    from hw_interface import frames
    q = np.array(msg.q, dtype=float)
    q /= np.linalg.norm(q)
    v = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
    if msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:
        v = frames.quat_rotate(q, v)
    return np.concatenate([frames.ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float)),
                           frames.ned_to_enu(v), frames.q_ned_frd_to_q_enu_flu(q),
                           frames.frd_to_flu(np.array([msg.rollspeed, msg.pitchspeed,
                                                       msg.yawspeed], dtype=float))])


@pytest.mark.parametrize("child", [mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_LOCAL_NED])
def test_the_light_decode_equals_pymavlink_and_the_frames_route(child):
    """`OdometryMessage.from_packet` gives pymavlink's fields (also for payloads whose
    trailing zeros MAVLink 2 dropped), and `decode_odometry` the state of `frames`."""
    from hw_interface.odometry import OdometryMessage
    rng = np.random.default_rng(7)
    sender = mavlink.MAVLink(None, srcSystem=3, srcComponent=9)
    for k in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        zeros_tail = k % 2 == 0          # reset_counter etc. 0: the payload is truncated
        msg = mavlink.MAVLink_odometry_message(
            int(rng.integers(0, 2**63)), mavlink.MAV_FRAME_LOCAL_NED, child,
            *rng.normal(scale=30, size=3), list(q), *rng.normal(scale=5, size=3),
            *rng.normal(scale=3, size=3), UNKNOWN_COV, UNKNOWN_COV,
            0 if zeros_tail else int(rng.integers(1, 256)),
            0 if zeros_tail else mavlink.MAV_ESTIMATOR_TYPE_VIO, 0)
        packet = bytes(msg.pack(sender))
        ref = mavlink.MAVLink(None).decode(bytearray(packet))
        light = OdometryMessage.from_packet(packet)
        assert (light.get_srcSystem(), light.get_srcComponent()) == (3, 9)
        for name in ("time_usec", "x", "y", "z", "vx", "vy", "vz", "rollspeed", "pitchspeed",
                     "yawspeed", "frame_id", "child_frame_id", "reset_counter",
                     "estimator_type", "quality"):
            assert getattr(light, name) == getattr(ref, name), name
        assert list(light.q) == list(ref.q)
        est = decode_odometry(light)
        np.testing.assert_allclose(est.x, _frames_route(ref), rtol=0, atol=1e-12)
        assert est.time_s == ref.time_usec * 1e-6 and est.reset_counter == ref.reset_counter
        # the floats kept beside the array are its numbers; the array is a read-only float64
        assert est.values == est.x.tolist() and est.x.dtype == np.float64
        assert not est.x.flags.writeable
        assert decode_odometry(ref).x.tolist() == est.x.tolist()
