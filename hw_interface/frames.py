"""Frame conventions between MAVLink (NED / FRD) and the controller (ENU / FLU).

This is the only module that knows both conventions; everything else in
:mod:`hw_interface` calls into it.

Frames
------
NED
    MAVLink local world frame: x north, y east, z down.
ENU
    Controller world frame: x east, y north, z up.
FRD
    MAVLink body frame: x forward, y right, z down.
FLU
    Controller body frame: x forward, y left, z up.

Quaternions are Hamilton, scalar first ``(qw, qx, qy, qz)``, and ``q_a_b``
rotates vectors from frame ``b`` into frame ``a`` (``v_a = q_a_b ⊗ v_b ⊗ q_a_b*``),
i.e. ``q_ned_frd`` is the body attitude as sent in MAVLink ATTITUDE_QUATERNION
and ODOMETRY. Functions accept a single vector/quaternion (shape ``(3,)`` /
``(4,)``) or a stack (``(N, 3)`` / ``(N, 4)``) and return the same shape. The
quaternion sign is never flipped, so a continuous input sequence stays
continuous.
"""

import numpy as np

# Both axis swaps are 180 degree rotations, so each matrix is its own inverse.
_R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_R_FLU_FRD = np.diag([1.0, -1.0, -1.0])

_SQRT_HALF = np.sqrt(0.5)
# 180 degrees about the (north + east) bisector maps N->E, E->N, D->U.
Q_ENU_NED = np.array([0.0, _SQRT_HALF, _SQRT_HALF, 0.0])
# 180 degrees about the forward axis maps R->L, D->U.
Q_FRD_FLU = np.array([0.0, 1.0, 0.0, 0.0])


def _as_vectors(v: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    if arr.shape[-1:] != (3,) or arr.ndim > 2:
        raise ValueError(f"{name} must have shape (3,) or (N, 3), got {arr.shape}")
    return arr


def _as_quaternions(q: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(q, dtype=float)
    if arr.shape[-1:] != (4,) or arr.ndim > 2:
        raise ValueError(f"{name} must have shape (4,) or (N, 4), got {arr.shape}")
    return arr


def ned_to_enu(vec_ned: np.ndarray) -> np.ndarray:
    """Express a world-frame vector (position, velocity, ...) given in NED in ENU.

    Parameters
    ----------
    vec_ned : array_like, shape (3,) or (N, 3)
        Vector(s) in NED.

    Returns
    -------
    numpy.ndarray, same shape
        Vector(s) in ENU: ``(east, north, -down)``.
    """
    return _as_vectors(vec_ned, "vec_ned") @ _R_ENU_NED.T


def enu_to_ned(vec_enu: np.ndarray) -> np.ndarray:
    """Express a world-frame vector given in ENU in NED (inverse of :func:`ned_to_enu`).

    Parameters
    ----------
    vec_enu : array_like, shape (3,) or (N, 3)

    Returns
    -------
    numpy.ndarray, same shape
        ``(north, east, -up)``.
    """
    return _as_vectors(vec_enu, "vec_enu") @ _R_ENU_NED.T


def frd_to_flu(vec_frd: np.ndarray) -> np.ndarray:
    """Express a body-frame vector (velocity, angular rate, ...) given in FRD in FLU.

    Parameters
    ----------
    vec_frd : array_like, shape (3,) or (N, 3)

    Returns
    -------
    numpy.ndarray, same shape
        ``(forward, -right, -down)``.
    """
    v = _as_vectors(vec_frd, "vec_frd")
    if v.ndim == 1:     # one message's vector: the axis flips without a matrix product
        return np.array([v[0], -v[1], -v[2]])
    return v @ _R_FLU_FRD.T


def flu_to_frd(vec_flu: np.ndarray) -> np.ndarray:
    """Express a body-frame vector given in FLU in FRD (inverse of :func:`frd_to_flu`).

    Parameters
    ----------
    vec_flu : array_like, shape (3,) or (N, 3)

    Returns
    -------
    numpy.ndarray, same shape
        ``(forward, -left, -up)``.
    """
    return _as_vectors(vec_flu, "vec_flu") @ _R_FLU_FRD.T


def quat_multiply(q_a_b: np.ndarray, q_b_c: np.ndarray) -> np.ndarray:
    """Hamilton product ``q_a_c = q_a_b ⊗ q_b_c``.

    Parameters
    ----------
    q_a_b, q_b_c : array_like, shape (4,) or (N, 4)
        Scalar-first quaternions; stacks broadcast against single quaternions.

    Returns
    -------
    numpy.ndarray, shape (4,) or (N, 4)
    """
    a = _as_quaternions(q_a_b, "q_a_b")
    b = _as_quaternions(q_b_c, "q_b_c")
    if a.ndim == 1 and b.ndim == 1:
        # one message's quaternion: the same products on Python floats (bit for bit),
        # without numpy's per-call cost on 4-vectors (moveaxis + stack: ~15 us of ~16)
        aw, ax, ay, az = a.tolist()
        bw, bx, by, bz = b.tolist()
        return np.array([aw * bw - ax * bx - ay * by - az * bz,
                         aw * bx + ax * bw + ay * bz - az * by,
                         aw * by - ax * bz + ay * bw + az * bx,
                         aw * bz + ax * by - ay * bx + az * bw])
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q_a_b: np.ndarray) -> np.ndarray:
    """Conjugate ``q_b_a`` of a unit quaternion ``q_a_b`` (its inverse rotation).

    Parameters
    ----------
    q_a_b : array_like, shape (4,) or (N, 4)

    Returns
    -------
    numpy.ndarray, same shape
    """
    return _as_quaternions(q_a_b, "q_a_b") * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_rotation_matrix(q_a_b: np.ndarray) -> np.ndarray:
    """Rotation matrix ``R_a_b`` with ``v_a = R_a_b @ v_b``.

    Parameters
    ----------
    q_a_b : array_like, shape (4,) or (N, 4)
        Unit quaternion(s); not renormalised here.

    Returns
    -------
    numpy.ndarray, shape (3, 3) or (N, 3, 3)
    """
    qw, qx, qy, qz = np.moveaxis(_as_quaternions(q_a_b, "q_a_b"), -1, 0)
    rows = [
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
        [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
        [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
    ]
    return np.moveaxis(np.array(rows), (0, 1), (-2, -1))


def quat_rotate(q_a_b: np.ndarray, vec_b: np.ndarray) -> np.ndarray:
    """Rotate vector(s) from frame ``b`` into frame ``a``.

    Parameters
    ----------
    q_a_b : array_like, shape (4,) or (N, 4)
    vec_b : array_like, shape (3,) or (N, 3)

    Returns
    -------
    numpy.ndarray, shape (3,) or (N, 3)
        ``vec_a``.
    """
    rot_a_b = quat_to_rotation_matrix(q_a_b)
    return np.einsum("...ij,...j->...i", rot_a_b, _as_vectors(vec_b, "vec_b"))


def q_ned_frd_to_q_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Convert a MAVLink attitude to the controller attitude.

    ``q_enu_flu = q_enu_ned ⊗ q_ned_frd ⊗ q_frd_flu``.

    Parameters
    ----------
    q_ned_frd : array_like, shape (4,) or (N, 4)
        Body FRD -> world NED rotation (MAVLink convention).

    Returns
    -------
    numpy.ndarray, same shape
        Body FLU -> world ENU rotation.
    """
    q = _as_quaternions(q_ned_frd, "q_ned_frd")
    return quat_multiply(quat_multiply(Q_ENU_NED, q), Q_FRD_FLU)


def q_enu_flu_to_q_ned_frd(q_enu_flu: np.ndarray) -> np.ndarray:
    """Convert a controller attitude to the MAVLink attitude.

    ``q_ned_frd = q_ned_enu ⊗ q_enu_flu ⊗ q_flu_frd`` (inverse of
    :func:`q_ned_frd_to_q_enu_flu`).

    Parameters
    ----------
    q_enu_flu : array_like, shape (4,) or (N, 4)
        Body FLU -> world ENU rotation.

    Returns
    -------
    numpy.ndarray, same shape
        Body FRD -> world NED rotation.
    """
    q = _as_quaternions(q_enu_flu, "q_enu_flu")
    return quat_multiply(quat_multiply(quat_conjugate(Q_ENU_NED), q), quat_conjugate(Q_FRD_FLU))


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """Heading from north, clockwise (MAVLink yaw) -> from east, counter-clockwise (ENU),
    wrapped to [-pi, pi). A yaw rate changes sign only (z down -> z up)."""
    return float((np.pi / 2 - yaw_ned_rad + np.pi) % (2 * np.pi) - np.pi)


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """The inverse of :func:`yaw_ned_to_enu` (the map is its own inverse)."""
    return yaw_ned_to_enu(yaw_enu_rad)
