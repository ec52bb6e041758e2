"""Closed-loop sensitivity and tube radii along the prediction (Sect. II-A/B, (40)).

Stage alignment: tubes computed from the QP solved at t_k describe "i steps after a known
state"; the QP prepared for t_{k+1} starts again from a known state, so its stage i takes
the radius of stage i (not i+1). This keeps rho_0 = 0: the first input always sees the
nominal bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightctl.model import POS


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


def sensitivity_tubes(A, B, M, gains, param_weight) -> Tubes:
    """Pi_{i+1} = (A_i + B_i F~_i) Pi_i + M_i, Theta_i = F~_i Pi_i, Pi_0 = 0 (8)-(9)."""
    N = A.shape[0]
    Pi = np.zeros((N + 1, A.shape[1], M.shape[2]))
    for i in range(N):
        Pi[i + 1] = (A[i] + B[i] @ gains[i]) @ Pi[i] + M[i]
    Theta = np.matmul(gains, Pi[:N])
    rho_u = np.sqrt(np.einsum("kjp,p,kjp->kj", Theta, param_weight, Theta))
    Pr = Pi[:, POS, :]
    position_tube = np.einsum("kap,p,kbp->kab", Pr, param_weight, Pr)
    covariance = np.einsum("kap,p,kbp->kab", Pi, param_weight, Pi)
    return Tubes(rho_u, position_tube, Pi, Theta, covariance)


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
