"""Closed-loop sensitivity and tube radii along the prediction (Sect. II-A/B, (40)).

Stage alignment: tubes computed from the QP solved at t_k describe "i steps after a known
state"; the QP prepared for t_{k+1} starts again from a known state, so its stage i takes
the radius of stage i (not i+1). This keeps rho_0 = 0: the first input always sees the
nominal bounds.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from flightctl import codegen
from flightctl.gains import pattern_key
from flightctl.model import NU, NX, POS


@dataclass
class Tubes:
    """rho_u (N, 4) input radii (19); position_tube (N+1, 3, 3) = Pi_r W Pi_r';
    state_sensitivity Pi (N+1, 13, 4); input_sensitivity Theta (N, 4, 4);
    state_covariance (N+1, 13, 13): Pi W Pi' (zoRO: Sigma), the matrix of every task tube
    rho^h = sqrt(grad_h' . grad_h) of (10)."""

    rho_u: np.ndarray
    position_tube: np.ndarray
    state_sensitivity: np.ndarray
    input_sensitivity: np.ndarray
    state_covariance: np.ndarray | None = None


def sensitivity_tubes(A, B, M, gains, param_weight, input_offset=None) -> Tubes:
    """Pi_{i+1} = (A_i + B_i F~_i) Pi_i + M_i, Theta_i = F~_i Pi_i, Pi_0 = 0 (8)-(9).

    `input_offset` (N, 4, n_p): a part of Theta_i beyond the feedback, Theta_i = F~_i Pi_i +
    input_offset_i, flown through the dynamics as every input deviation is
    (`estimation.tube_learning`: the re-planned inputs following the estimate)."""
    N = A.shape[0]
    Pi = np.zeros((N + 1, A.shape[1], M.shape[2]))
    Theta = np.zeros((N, B.shape[2], M.shape[2]))
    offset = np.zeros_like(Theta) if input_offset is None else input_offset
    for i in range(N):
        Theta[i] = gains[i] @ Pi[i] + offset[i]
        Pi[i + 1] = A[i] @ Pi[i] + B[i] @ Theta[i] + M[i]
    rho_u = np.sqrt(np.einsum("kjp,p,kjp->kj", Theta, param_weight, Theta))
    Pr = Pi[:, POS, :]
    position_tube = np.einsum("kap,p,kbp->kab", Pr, param_weight, Pr)
    covariance = np.einsum("kap,p,kbp->kab", Pi, param_weight, Pi)
    return Tubes(rho_u, position_tube, Pi, Theta, covariance)


def _sensitivity_step(n_p: int, pattern: tuple | None) -> ca.Function:
    """One stage of (8)-(9), (19) in SX, on transposed blocks (numpy's C-order blocks are
    CasADi's column-major transposes, so the buffers are filled without transposing):
    (Pi_i', A_i', B_i', F~_i', M_i', w) -> (Pi_{i+1}', Theta_i', rho_i, Pi_{i+1} W Pi_{i+1}'),
    with Pi_{i+1} = A_i Pi_i + B_i Theta_i + M_i ((8) with Theta_i = F~_i Pi_i) and A_i's
    entries outside `pattern` (where it can be nonzero) left out. The covariance is
    symmetric: each entry below the diagonal is its mirror's value."""
    PiT, AT = ca.SX.sym("Pi", n_p, NX), ca.SX.sym("A", NX, NX)
    BT, KT = ca.SX.sym("B", NU, NX), ca.SX.sym("F", NX, NU)
    MT, w = ca.SX.sym("M", n_p, NX), ca.SX.sym("w", n_p)
    A = AT.T
    if pattern is not None:
        rows, cols = np.nonzero(np.reshape(pattern, (NX, NX)))
        A = ca.project(A, ca.Sparsity.triplet(NX, NX, rows.tolist(), cols.tolist()))
    Pi = PiT.T
    Theta = ca.mtimes(KT.T, Pi)
    Pi_next = ca.mtimes(A, Pi) + ca.mtimes(BT.T, Theta) + MT.T
    rho = ca.sqrt(ca.mtimes(Theta * Theta, w))
    weighted = Pi_next * ca.repmat(w.T, NX, 1)
    cov = ca.SX.zeros(NX, NX)
    for a in range(NX):
        for b in range(a, NX):
            cov[a, b] = ca.dot(weighted[a, :], Pi_next[b, :])
            cov[b, a] = cov[a, b]
    return ca.Function("sensitivity_step", [PiT, AT, BT, KT, MT, w],
                       [Pi_next.T, Theta.T, rho, cov])


@functools.lru_cache(maxsize=8)
def _sensitivity_function(horizon: int, n_p: int, pattern: tuple | None) -> ca.Function:
    """(A', B', F~', M', w) of every stage -> (Pi_0..Pi_N, Theta, rho, covariance 0..N),
    Pi_0 = 0 and its covariance 0 included."""
    acc = _sensitivity_step(n_p, pattern).mapaccum("sensitivity", horizon, [0], [0])
    stage_in = acc.mx_in()[1:5]
    w = ca.MX.sym("w", n_p)
    Pi, Theta, rho, cov = acc.call([ca.MX.zeros(n_p, NX)] + stage_in
                                   + [ca.repmat(w, 1, horizon)])
    f = ca.Function("sensitivity", stage_in + [w],
                    [ca.horzcat(ca.MX.zeros(n_p, NX), Pi), Theta, rho,
                     ca.horzcat(ca.MX.zeros(NX, NX), cov)])
    sparse = "" if pattern is None else "_sparse"
    return codegen.compile_functions([f], f"sensitivity{sparse}_N{horizon}",
                                     f"the sensitivity tubes for N = {horizon}",
                                     native=True)["sensitivity"]


class TubeKernel:
    """`sensitivity_tubes` as generated C (one call instead of a Python loop over the
    stages); the same numbers to round-off (`tests/test_tubes.py`). `state_pattern`
    (13, 13) bool: where the stages' A can be nonzero (`model.state_jacobian_pattern`)."""

    def __init__(self, horizon: int, n_params: int = 4,
                 state_pattern: np.ndarray | None = None):
        self.N = N = horizon
        self.call = codegen.BufferedCall(_sensitivity_function(horizon, n_params,
                                                               pattern_key(state_pattern)))
        A, B, K, M, self.w = self.call.inputs
        self.A = A.reshape(N, NX, NX)
        self.B = B.reshape(N, NX, NU)
        self.K = K.reshape(N, NU, NX)
        self.M = M.reshape(N, NX, n_params)
        Pi, Theta, rho, cov = self.call.outputs
        self._Pi = Pi.reshape(N + 1, NX, n_params)      # Pi_0 = 0 .. Pi_N
        self._Theta = Theta.reshape(N, NU, n_params)
        self._rho = rho                                  # (N, 4)
        self._cov = cov.reshape(N + 1, NX, NX)           # symmetric

    def __call__(self, A, B, M, gains, param_weight) -> Tubes:
        self.A[:] = A
        self.B[:] = B
        self.K[:] = gains
        self.M[:] = M
        self.w[:] = np.reshape(param_weight, self.w.shape)
        self.call()
        covariance = self._cov.copy()
        return Tubes(self._rho.copy(), covariance[:, POS, POS].copy(), self._Pi.copy(),
                     self._Theta.copy(), covariance)


def zoro_tubes(A, B, M, gain, param_weight) -> Tubes:
    """zoRO (40): Sigma_{i+1} = (A+BK) Sigma (A+BK)' + M W M', rho_j = sqrt(K Sigma K')_jj."""
    N = A.shape[0]
    Sigma = np.zeros((N + 1, A.shape[1], A.shape[1]))
    noise = np.einsum("kxp,p,kyp->kxy", M, param_weight, M)
    for i in range(N):
        closed = A[i] + B[i] @ gain
        Sigma[i + 1] = closed @ Sigma[i] @ closed.T + noise[i]
    KS = np.einsum("ux,kxy,vy->kuv", gain, Sigma[:N], gain)
    rho_u = np.sqrt(np.maximum(np.einsum("kuu->ku", KS), 0.0))
    return Tubes(rho_u, Sigma[:, POS, POS].copy(), np.zeros((N + 1, A.shape[1], M.shape[2])),
                 np.zeros((N, gain.shape[0], M.shape[2])), Sigma)


def task_tube_radii(state_sensitivity, param_weight, state_index: int) -> np.ndarray:
    """rho^h (N,) of a constraint on x_{i+1}[state_index] by (10): sqrt(e' Pi W Pi' e)."""
    row = state_sensitivity[1:, state_index, :]
    return np.sqrt(np.einsum("kp,p,kp->k", row, param_weight, row))


def cap_radii(rho: np.ndarray, cap: float) -> tuple[np.ndarray, int]:
    """rho clipped to `cap`, and how many entries were clipped.

    While inputs saturate, Pi grows and rho can pass half the input range; uncapped, the
    tightened lower bound would cross the upper one and the QP would become infeasible.
    """
    capped = rho > cap
    return np.minimum(rho, cap), int(np.count_nonzero(capped))
