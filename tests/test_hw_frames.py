"""Frame conversions, checked against scipy's rotations and hand-worked cases."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hw_interface import frames


def _scipy_to_wxyz(rot: Rotation) -> np.ndarray:
    x, y, z, w = np.moveaxis(rot.as_quat(), -1, 0)
    return np.stack([w, x, y, z], axis=-1)


def _assert_same_rotation(q_a: np.ndarray, q_b: np.ndarray) -> None:
    # q and -q are the same rotation.
    assert min(np.abs(q_a - q_b).max(), np.abs(q_a + q_b).max()) < 1e-9, (q_a, q_b)


def _q_ned_frd_from_ypr(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    # Aerospace convention: intrinsic Z-Y'-X'' on NED/FRD.
    return _scipy_to_wxyz(Rotation.from_euler("ZYX", [yaw_deg, pitch_deg, roll_deg], degrees=True))


def test_world_vectors_known_values_and_round_trip():
    np.testing.assert_array_equal(frames.ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(frames.enu_to_ned([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])
    rng = np.random.default_rng(0)
    vec_ned = rng.normal(size=(50, 3))
    np.testing.assert_allclose(frames.enu_to_ned(frames.ned_to_enu(vec_ned)), vec_ned)


def test_body_vectors_known_values_and_round_trip():
    np.testing.assert_array_equal(frames.frd_to_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(frames.flu_to_frd([1.0, -2.0, -3.0]), [1.0, 2.0, 3.0])
    rng = np.random.default_rng(1)
    vec_frd = rng.normal(size=(50, 3))
    np.testing.assert_allclose(frames.flu_to_frd(frames.frd_to_flu(vec_frd)), vec_frd)


def test_quaternion_helpers_match_scipy():
    rng = np.random.default_rng(2)
    rot_a_b = Rotation.random(20, random_state=rng)
    rot_b_c = Rotation.random(20, random_state=rng)
    q_a_c = frames.quat_multiply(_scipy_to_wxyz(rot_a_b), _scipy_to_wxyz(rot_b_c))
    for q_ours, q_ref in zip(q_a_c, _scipy_to_wxyz(rot_a_b * rot_b_c), strict=True):
        _assert_same_rotation(q_ours, q_ref)

    np.testing.assert_allclose(
        frames.quat_to_rotation_matrix(_scipy_to_wxyz(rot_a_b)), rot_a_b.as_matrix(), atol=1e-12
    )
    vec_b = rng.normal(size=(20, 3))
    np.testing.assert_allclose(
        frames.quat_rotate(_scipy_to_wxyz(rot_a_b), vec_b), rot_a_b.apply(vec_b), atol=1e-12
    )
    q_a_b = _scipy_to_wxyz(rot_a_b)
    for q_b_a, q_ref in zip(
        frames.quat_conjugate(q_a_b), _scipy_to_wxyz(rot_a_b.inv()), strict=True
    ):
        _assert_same_rotation(q_b_a, q_ref)


def test_identity_attitude_maps_to_180_degree_roll_about_the_bisector():
    # Level, nose north in NED: in ENU the nose (x) points north = +y, left = west = -x.
    q_enu_flu = frames.q_ned_frd_to_q_enu_flu(np.array([1.0, 0.0, 0.0, 0.0]))
    rot_enu_flu = frames.quat_to_rotation_matrix(q_enu_flu)
    np.testing.assert_allclose(rot_enu_flu @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rot_enu_flu @ [0, 1, 0], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rot_enu_flu @ [0, 0, 1], [0, 0, 1], atol=1e-12)


def test_facing_east_in_ned_is_yaw_zero_in_enu():
    q_ned_frd = _q_ned_frd_from_ypr(90.0, 0.0, 0.0)
    q_enu_flu = frames.q_ned_frd_to_q_enu_flu(q_ned_frd)
    _assert_same_rotation(q_enu_flu, np.array([1.0, 0.0, 0.0, 0.0]))


def test_ned_yaw_maps_to_enu_yaw_90_minus_yaw():
    for yaw_ned_deg in (-170.0, -45.0, 0.0, 30.0, 135.0):
        q_enu_flu = frames.q_ned_frd_to_q_enu_flu(_q_ned_frd_from_ypr(yaw_ned_deg, 0.0, 0.0))
        expected = _scipy_to_wxyz(Rotation.from_euler("z", 90.0 - yaw_ned_deg, degrees=True))
        _assert_same_rotation(q_enu_flu, expected)


def test_pitch_up_in_frd_stays_pitch_up_in_flu():
    q_enu_flu = frames.q_ned_frd_to_q_enu_flu(_q_ned_frd_from_ypr(40.0, 10.0, 0.0))
    nose_enu = frames.quat_rotate(q_enu_flu, [1.0, 0.0, 0.0])
    assert nose_enu[2] == pytest.approx(np.sin(np.radians(10.0)))


def test_roll_right_in_frd_lowers_the_left_side_in_flu():
    # Positive FRD roll = right wing down, so the left side (FLU +y) goes up.
    q_enu_flu = frames.q_ned_frd_to_q_enu_flu(_q_ned_frd_from_ypr(0.0, 0.0, 20.0))
    left_enu = frames.quat_rotate(q_enu_flu, [0.0, 1.0, 0.0])
    assert left_enu[2] == pytest.approx(np.sin(np.radians(20.0)))


def test_body_vectors_agree_in_both_conventions():
    # A physical body vector rotated to the world frame is the same arrow either way.
    rng = np.random.default_rng(3)
    rot_ned_frd = Rotation.random(30, random_state=rng)
    vec_frd = rng.normal(size=(30, 3))
    q_enu_flu = frames.q_ned_frd_to_q_enu_flu(_scipy_to_wxyz(rot_ned_frd))
    via_mavlink = frames.ned_to_enu(rot_ned_frd.apply(vec_frd))
    via_controller = frames.quat_rotate(q_enu_flu, frames.frd_to_flu(vec_frd))
    np.testing.assert_allclose(via_controller, via_mavlink, atol=1e-12)


def test_attitude_round_trip_is_exact_up_to_rounding():
    rng = np.random.default_rng(4)
    q_ned_frd = _scipy_to_wxyz(Rotation.random(50, random_state=rng))
    back = frames.q_enu_flu_to_q_ned_frd(frames.q_ned_frd_to_q_enu_flu(q_ned_frd))
    np.testing.assert_allclose(back, q_ned_frd, atol=1e-12)


@pytest.mark.parametrize(
    "func, bad",
    [
        (frames.ned_to_enu, np.zeros(4)),
        (frames.frd_to_flu, np.zeros((2, 2))),
        (frames.q_ned_frd_to_q_enu_flu, np.zeros(3)),
        (frames.quat_conjugate, np.zeros((1, 2, 4))),
    ],
)
def test_wrong_shapes_are_rejected(func, bad):
    with pytest.raises(ValueError, match="shape"):
        func(bad)
