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
    gate = OdometryFilter(vehicle_system_id=VEHICLE_SYSTEM_ID)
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
        (_odometry(time_usec=3_000, reset_counter=1), RejectReason.ESTIMATOR_RESET),
        (_odometry(time_usec=4_000, reset_counter=1), None),  # new counter accepted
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
        RejectReason.TIME_BACKWARDS: 2,
        RejectReason.ESTIMATOR_RESET: 1,
    }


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
