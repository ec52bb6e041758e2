"""MPC feedback gains from the KKT system of the solved QP (Sect. III-B, App. A).

Two routes to the same numbers:

* `kkt_lu_gains`, the paper's: assemble the regularised KKT matrix (32) of the
  multiple-shooting QP restricted to the active set, factorise it (sparse LU), solve for
  dy/dx_hat (28), read F_{k+i|k} and P_{k+i|k} (30) and form F~ = F P^-1 (31).
* `riccati_gains`, the fast path: eliminating mu_A from (32) leaves an equality-constrained
  LQ problem with stage Hessians H + G_A' (Lambda / varrho) G_A; its backward Riccati
  recursion yields the stage gains F~_{k+i|k+i} directly in O(N).

Both take an `ActiveSet`, which the tube policy chooses (Remark 3).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from flightctl import codegen
from flightctl.model import NU, NX


@dataclass
class ActiveSet:
    """Active inequalities and their multipliers |mu| (> 0 where active, 0 elsewhere).

    input_multiplier (N, 4): input bounds of stage i; state_multiplier (N,): the path
    constraint row of stage i, which acts on z_{i+1}; or (N, R) with state_gradient
    (N, R, 13): rows G x_{i+1} of stage i (the envelope's and the aperture's).
    """

    input_multiplier: np.ndarray
    state_multiplier: np.ndarray
    state_gradient: np.ndarray | None = None

    def state_rows(self):
        """(stage, multiplier, gradient (13,)) of every active path row."""
        if self.state_gradient is None:
            e = np.zeros(NX)
            e[STATE_ROW_INDEX] = 1.0
            for i in np.nonzero(self.state_multiplier > 0)[0]:
                yield i, self.state_multiplier[i], e
            return
        for i, r in zip(*np.nonzero(self.state_multiplier > 0), strict=True):
            yield i, self.state_multiplier[i, r], self.state_gradient[i, r]

    @staticmethod
    def empty(N: int) -> ActiveSet:
        return ActiveSet(np.zeros((N, NU)), np.zeros(N))


STATE_ROW_INDEX = 2  # the aperture row constrains z


def regularised_stage_hessians(Hx, Hu, active: ActiveSet, varrho: float):
    """Hx (N+1,13,13), Hu (N,4,4) plus G_A' (Lambda / varrho) G_A, stage by stage."""
    Hx, Hu = Hx.copy(), Hu.copy()
    idx = np.arange(NU)
    Hu[:, idx, idx] += active.input_multiplier / varrho
    if active.state_gradient is None:
        Hx[1:, STATE_ROW_INDEX, STATE_ROW_INDEX] += active.state_multiplier / varrho
    else:
        Hx[1:] += np.einsum("nr,nri,nrj->nij", active.state_multiplier / varrho,
                            active.state_gradient, active.state_gradient)
    return Hx, Hu


def riccati_gains(A, B, Hx, Hu, active: ActiveSet, varrho: float) -> np.ndarray:
    """Stage gains F~ (N, 4, 13) by the backward Riccati recursion; F~_0 = F_{k|k}."""
    Q, R = regularised_stage_hessians(Hx, Hu, active, varrho)
    N = A.shape[0]
    K = np.empty((N, NU, NX))
    P = Q[N]
    for i in range(N - 1, -1, -1):
        BtP = B[i].T @ P
        K[i] = -np.linalg.solve(R[i] + BtP @ B[i], BtP @ A[i])
        P = Q[i] + A[i].T @ P @ (A[i] + B[i] @ K[i])
        P = 0.5 * (P + P.T)
    return K


@functools.lru_cache(maxsize=8)
def _riccati_function(horizon: int) -> ca.Function:
    """The backward recursion as one compiled loop: (P_N, reversed stage data) -> K."""
    P, A, Q = (ca.SX.sym(n, NX, NX) for n in ("P", "A", "Q"))
    B, R = ca.SX.sym("B", NX, NU), ca.SX.sym("R", NU, NU)
    BtP = ca.mtimes(B.T, P)
    K = -ca.solve(R + ca.mtimes(BtP, B), ca.mtimes(BtP, A))
    P_prev = Q + ca.mtimes(ca.mtimes(A.T, P), A + ca.mtimes(B, K))
    step = ca.Function("riccati_step", [P, A, B, Q, R], [0.5 * (P_prev + P_prev.T), K])
    loop = step.mapaccum("riccati", horizon)
    return codegen.compile_functions([loop], f"riccati_N{horizon}",
                                    f"the Riccati gain recursion for N = {horizon}")["riccati"]


class RiccatiKernel:
    """`riccati_gains` as generated C: the same recursion, about 20x faster than numpy."""

    def __init__(self, horizon: int):
        self.N = horizon
        self.call = codegen.BufferedCall(_riccati_function(horizon))
        P_N, A, B, Q, R = self.call.inputs
        N = horizon
        self.P_N = P_N                                  # (13, 13), symmetric
        self.A = A.reshape(N, NX, NX)                   # stage N-1-i, transposed
        self.B = B.reshape(N, NU, NX)
        self.Q = Q.reshape(N, NX, NX)
        self.R = R.reshape(N, NU, NU)
        self.K = self.call.outputs[1].reshape(N, NX, NU)

    def __call__(self, A, B, Hx, Hu, active: ActiveSet, varrho: float) -> np.ndarray:
        Q, R = regularised_stage_hessians(Hx, Hu, active, varrho)
        self.P_N[:] = Q[self.N]
        self.A[:] = A[::-1].transpose(0, 2, 1)
        self.B[:] = B[::-1].transpose(0, 2, 1)
        self.Q[:] = Q[self.N - 1::-1]
        self.R[:] = R[::-1]
        self.call()
        return self.K[::-1].transpose(0, 2, 1).copy()


@dataclass
class KKTSensitivity:
    """Blocks of dy/dx_hat: F_{k+i|k} (N, 4, 13), P_{k+i|k} (N+1, 13, 13), and the gains."""

    input_sensitivity: np.ndarray
    state_sensitivity: np.ndarray
    gains: np.ndarray


def kkt_matrix(A, B, Hx, Hu, active: ActiveSet, varrho: float) -> tuple[sp.csc_matrix, dict]:
    """The regularised KKT matrix (32) with w = (x_0..x_N, u_0..u_{N-1}); and index maps."""
    N = A.shape[0]
    n_x, n_w = (N + 1) * NX, (N + 1) * NX + N * NU
    x_at = lambda i: i * NX  # noqa: E731
    u_at = lambda i: n_x + i * NU  # noqa: E731
    blocks_r, blocks_c, blocks_v = [], [], []

    def put(r0, c0, M):
        r, c = np.nonzero(M)
        blocks_r.append(r + r0)
        blocks_c.append(c + c0)
        blocks_v.append(M[r, c])

    for i in range(N + 1):
        put(x_at(i), x_at(i), Hx[i])
    for i in range(N):
        put(u_at(i), u_at(i), Hu[i])
    # E: x_0 = x_hat, x_{i+1} - A x_i - B u_i = 0; rows after w
    eq0 = n_w
    rows = [(eq0, x_at(0), np.eye(NX))]
    for i in range(N):
        r = eq0 + (i + 1) * NX
        rows += [(r, x_at(i + 1), np.eye(NX)), (r, x_at(i), -A[i]), (r, u_at(i), -B[i])]
    # G_A rows (sign irrelevant for the gains: it cancels in G' mu, mu's block is diagonal)
    ineq0 = eq0 + (N + 1) * NX
    k = 0
    reg = []
    for i, j in zip(*np.nonzero(active.input_multiplier > 0), strict=True):
        e = np.zeros((1, NU))
        e[0, j] = 1.0
        rows.append((ineq0 + k, u_at(i), e))
        reg.append(-varrho / active.input_multiplier[i, j])
        k += 1
    for i, mu, grad in active.state_rows():
        rows.append((ineq0 + k, x_at(i + 1), grad[None, :]))
        reg.append(-varrho / mu)
        k += 1
    for r0, c0, M in rows:
        put(r0, c0, M)
        put(c0, r0, M.T)
    n = ineq0 + k
    if k:
        put(ineq0, ineq0, np.diag(reg))
    K = sp.csc_matrix((np.concatenate(blocks_v), (np.concatenate(blocks_r),
                                                  np.concatenate(blocks_c))), shape=(n, n))
    return K, {"x": x_at, "u": u_at, "eq0": eq0, "n": n}


def kkt_lu_gains(A, B, Hx, Hu, active: ActiveSet, varrho: float) -> KKTSensitivity:
    """Gains by sparse LU of the regularised KKT matrix (the paper's route)."""
    N = A.shape[0]
    K, at = kkt_matrix(A, B, Hx, Hu, active, varrho)
    rhs = np.zeros((at["n"], NX))
    # dR/dx_hat = -I on the initial-state rows; dy/dx_hat = -K^-1 dR/dx_hat
    rhs[at["eq0"]:at["eq0"] + NX] = np.eye(NX)
    dy = spla.splu(K).solve(rhs)
    P = np.stack([dy[at["x"](i):at["x"](i) + NX] for i in range(N + 1)])
    F = np.stack([dy[at["u"](i):at["u"](i) + NU] for i in range(N)])
    gains = np.empty((N, NU, NX))
    gains[0] = F[0]
    # F~_i = F_i P_i^-1, i.e. solve P_i' F~_i' = F_i'
    gains[1:] = np.linalg.solve(P[1:N].transpose(0, 2, 1), F[1:].transpose(0, 2, 1)
                                ).transpose(0, 2, 1)
    return KKTSensitivity(F, P, gains)
