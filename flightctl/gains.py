"""MPC feedback gains from the KKT system of the solved QP (Sect. III-B, App. A).

Two routes to the same numbers:

* `kkt_lu_gains`, the paper's: assemble the regularised KKT matrix (32) of the
  multiple-shooting QP restricted to the active set, factorise it (sparse LU), solve for
  dy/dx_hat (28), read F_{k+i|k} and P_{k+i|k} (30) and form F~ = F P^-1 (31).
* `riccati_gains`, the fast path: eliminating mu_A from (32) leaves an equality-constrained
  LQ problem with stage Hessians H + G_A' (Lambda / varrho) G_A; its backward Riccati
  recursion yields the stage gains F~_{k+i|k+i} directly in O(N).

Both take an `ActiveSet`, which the tube policy chooses (Remark 3).

Which gains the tubes use (`TubeGains`, config `tube_gains`):

* ``paper``: F~_{k+i|k+i} (31). Near the end of the horizon these are the gains of a
  problem with only the terminal weight left to go: they weaken and the tail of the tubes
  collapses, although the vehicle is in fact flown by the receding controller, whose gain
  at every instant is a full-horizon gain.
* ``infinite-tail``: the same two routes on the gain problem whose terminal Hessian is the
  infinite-horizon cost-to-go of the last stage's linearisation (the DARE, solved by the
  Riccati recursion continued past N until it converges, warm-started across cycles:
  `DareKernel`); the QP itself is untouched.
* ``receding``: stage i gets the one-step gain of its own linearisation and active set
  (A_i, B_i, R~_i) against the full-horizon cost-to-go P_1 of the plan, the cost-to-go
  F_{k|k} itself is computed from: F_{k|k} at stage 0, and at every stage a gain with N - 1
  stages to go, as the receding controller will apply there. Both routes give P_1: the
  Riccati recursion directly, KKT-LU from the multipliers, P_1 = -(d lambda_1/d x_hat)
  P_{k+1|k}^-1 (lambda_1 = -grad V_1).
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from flightctl import codegen
from flightctl.model import NU, NX, QUAT


class TubeGains(enum.Enum):
    PAPER = "paper"
    INFINITE_TAIL = "infinite-tail"
    RECEDING = "receding"


class Remark3(enum.Enum):
    """Where an input bound active only because of the tightening is left out of the gains.

    ``all-stages`` (the paper's Remark 3): at every stage. ``own-stage``: only at its own
    stage; the cost-to-go behind it keeps it active. Why: the gain that flies at t_{k+i} is
    F_{0|0} of the QP solved there, whose first input has the nominal bounds (rho_0 = 0)
    but whose later stages are tightened; where a tightened bound is active there, the
    first input does the work the later ones cannot, and its gain is larger than that of a
    problem without those bounds (track-B: stage 1 of the tubes 81-90 % covered with
    all-stages, docs/results/tube_gains.md)."""

    ALL_STAGES = "all-stages"
    OWN_STAGE = "own-stage"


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
    """Hx (N+1,13,13), Hu (N,4,4) plus G_A' (Lambda / varrho) G_A, stage by stage (only
    where something is active: adding zeros would change nothing)."""
    Hx, Hu = Hx.copy(), regularised_input_hessians(Hu, active, varrho)
    if active.state_gradient is None:
        Hx[1:, STATE_ROW_INDEX, STATE_ROW_INDEX] += active.state_multiplier / varrho
        return Hx, Hu
    held = np.nonzero(active.state_multiplier.any(axis=1))[0]
    if held.size:
        grad = active.state_gradient[held]
        weighted = grad * (active.state_multiplier[held] / varrho)[:, :, None]
        Hx[held + 1] += np.matmul(weighted.transpose(0, 2, 1), grad)
    return Hx, Hu


def riccati_gains(A, B, Hx, Hu, active: ActiveSet, varrho: float,
                  with_cost_to_go: bool = False):
    """Stage gains F~ (N, 4, 13) by the backward Riccati recursion; F~_0 = F_{k|k}.
    With `with_cost_to_go`, also P_1 (13, 13), the Hessian of the cost-to-go at stage 1."""
    Q, R = regularised_stage_hessians(Hx, Hu, active, varrho)
    N = A.shape[0]
    K = np.empty((N, NU, NX))
    P = Q[N]
    P_1 = P
    for i in range(N - 1, -1, -1):
        if i == 0:
            P_1 = P
        BtP = B[i].T @ P
        K[i] = -np.linalg.solve(R[i] + BtP @ B[i], BtP @ A[i])
        P = Q[i] + A[i].T @ P @ (A[i] + B[i] @ K[i])
        P = 0.5 * (P + P.T)
    return (K, P_1) if with_cost_to_go else K


def riccati_cost_to_go(A, B, Hx, Hu, active: ActiveSet, varrho: float) -> np.ndarray:
    """P_1 .. P_N (N, 13, 13) of the backward Riccati recursion (P_{i+1} behind stage i)."""
    Q, R = regularised_stage_hessians(Hx, Hu, active, varrho)
    N = A.shape[0]
    P_next = np.empty((N, NX, NX))
    P = Q[N]
    for i in range(N - 1, -1, -1):
        P_next[i] = P
        BtP = B[i].T @ P
        K = -np.linalg.solve(R[i] + BtP @ B[i], BtP @ A[i])
        P = Q[i] + A[i].T @ P @ (A[i] + B[i] @ K)
        P = 0.5 * (P + P.T)
    return P_next


def model_sensitivity(A, B, Hx, Hu, active: ActiveSet, varrho: float, M,
                      u_ref_sensitivity) -> np.ndarray:
    """G = du_0/dp (4, n_p) of the gain problem's first input to its model's parameters:
    a change delta moves the defect of every stage by M_i delta (M (N, 13, n_p)) and the
    input reference by `u_ref_sensitivity` delta (4, n_p). The backward Riccati recursion
    with those affine terms, P_{i+1} the cost-to-go behind stage i, s the derivative of its
    linear term (s_N = 0):

        k_i = -(R~_i + B_i' P_{i+1} B_i)^-1 (B_i' (P_{i+1} M_i + s_{i+1}) - H_u,i U),
        s_i = A_i' (P_{i+1} (B_i k_i + M_i) + s_{i+1}),   G = k_0."""
    _, R = regularised_stage_hessians(Hx, Hu, active, varrho)
    P_next = riccati_cost_to_go(A, B, Hx, Hu, active, varrho)
    s = np.zeros((A.shape[1], M.shape[2]))
    for i in range(A.shape[0] - 1, -1, -1):
        P, Bt = P_next[i], B[i].T
        k = -np.linalg.solve(R[i] + Bt @ P @ B[i],
                             Bt @ (P @ M[i] + s) - Hu[i] @ u_ref_sensitivity)
        s = A[i].T @ (P @ (B[i] @ k + M[i]) + s)
    return k


def regularised_input_hessians(Hu, active: ActiveSet, varrho: float) -> np.ndarray:
    """Hu (N, 4, 4) plus the active input bounds' Lambda / varrho (`active` inputs only)."""
    R = Hu.copy()
    stage, j = np.nonzero(active.input_multiplier)
    R[stage, j, j] += active.input_multiplier[stage, j] / varrho
    return R


def one_step_gains(A, B, Hu, own: ActiveSet, varrho: float, P_next) -> np.ndarray:
    """F_i = -(R~_i + B_i' P B_i)^-1 B_i' P A_i (N, 4, 13) per stage, R~_i regularised by
    the stage's own active inputs `own`, P = P_next (N, 13, 13) or one (13, 13) for all."""
    R = regularised_input_hessians(Hu, own, varrho)
    BtP = np.matmul(B.transpose(0, 2, 1), P_next)
    return -np.linalg.solve(R + BtP @ B, BtP @ A)


def receding_gains(A, B, Hu, active: ActiveSet, varrho: float, cost_to_go_1) -> np.ndarray:
    """`receding`: F_i = -(R~_i + B_i' P_1 B_i)^-1 B_i' P_1 A_i per stage, R~ regularised
    by the stage's own active inputs (Remark 4). Stage 0 gives F_{k|k} exactly."""
    return one_step_gains(A, B, Hu, active, varrho, cost_to_go_1)


def with_terminal_hessian(Hx: np.ndarray, terminal: np.ndarray) -> np.ndarray:
    """Hx (N+1, 13, 13) with the terminal block replaced (`infinite-tail`)."""
    out = Hx.copy()
    out[-1] = terminal
    return out


DARE_CHUNK_STEPS = 8        # Riccati steps per compiled call (about 35 us)
DARE_TOL = 1e-6             # cold start: converged when K changes less over one chunk
DARE_MAX_CHUNKS_COLD = 500  # cold start: at most 4000 steps


@functools.lru_cache(maxsize=4)
def _dare_function(steps: int, pattern: Pattern = None) -> ca.Function:
    """(P_start, q, A, B, Q, R) -> (P, change): `steps` Riccati steps
    P <- Q + A'P(A + BK), K = -(R + B'PB)^-1 B'PA on one stage's data in the 12 error-state
    coordinates T' x (`tangent_basis`, T built from q here too), P returned as T P_12 T',
    and the relative change of the gain K over the steps. `pattern`: where A can be
    nonzero (T mixes only the quaternion's rows, so T'AT keeps that pattern there)."""
    P0, A, Q = (ca.MX.sym(n, NX, NX) for n in ("P", "A", "Q"))
    B, R, q = ca.MX.sym("B", NX, NU), ca.MX.sym("R", NU, NU), ca.MX.sym("q", 4)
    T = _tangent_basis_sx()(q)
    Ar, Br, Qr = T.T @ A @ T, T.T @ B, T.T @ Q @ T
    step = _riccati_step(NX - 1, _tangent_pattern(pattern))
    Pr, K_first = step(T.T @ P0 @ T, Ar, Br, Qr, R)
    K = K_first
    for _ in range(steps - 1):
        Pr, K = step(Pr, Ar, Br, Qr, R)
    change = ca.mmax(ca.fabs(K - K_first)) / ca.mmax(ca.fabs(K))
    P = T @ Pr @ T.T
    return ca.Function("dare_steps", [P0, q, A, B, Q, R], [0.5 * (P + P.T), change])


# where a stage's A can be nonzero: a flattened (13, 13) bool tuple (hashable, for the
# compiled-function caches), or None for dense
Pattern = tuple | None


def pattern_key(pattern: np.ndarray | None) -> Pattern:
    return None if pattern is None else tuple(bool(v) for v in np.ravel(pattern))


def _tangent_pattern(pattern: Pattern) -> Pattern:
    """The pattern of T'AT (12, 12): T (`tangent_basis`) is the identity outside the
    quaternion block, where it is a dense 4 x 3 block."""
    if pattern is None:
        return None
    T = np.zeros((NX, NX - 1), dtype=int)
    T[:6, :6] = np.eye(6, dtype=int)
    T[QUAT, 6:9] = 1
    T[10:, 9:] = np.eye(3, dtype=int)
    S = np.reshape(pattern, (NX, NX)).astype(int)
    return pattern_key((T.T @ S @ T) > 0)


def _tangent_basis_sx() -> ca.Function:
    """`tangent_basis` as a CasADi function of q (4,): the reflection about v = n + s e_qw,
    s = sign(q_w) (|v| >= sqrt 2 for every unit q), its qw column removed."""
    q = ca.SX.sym("q", 4)
    n = ca.vertcat(ca.SX.zeros(6), q / ca.norm_2(q), ca.SX.zeros(3))
    s = ca.if_else(q[0] >= 0, 1, -1)
    v = n + s * ca.DM.eye(NX)[:, 6]
    H = ca.SX.eye(NX) - 2 * (v @ v.T) / ca.dot(v, v)
    return ca.Function("tangent_basis", [q], [ca.horzcat(H[:, 0:6], H[:, 7:NX])])


def tangent_basis(x_bar) -> np.ndarray:
    """T (13, 12): an orthonormal basis of the states orthogonal to the quaternion-norm
    direction n = (0, q/|q|, 0) at x_bar: the Householder reflection about
    v = n + sign(q_w) e_qw without its q_w column (the generated DARE builds the same)."""
    n = np.zeros(NX)
    n[QUAT] = x_bar[QUAT] / np.linalg.norm(x_bar[QUAT])
    v = n.copy()
    v[6] += 1.0 if n[6] >= 0 else -1.0
    H = np.eye(NX) - 2.0 * np.outer(v, v) / (v @ v)
    return np.delete(H, 6, axis=1)


class DareKernel:
    """The infinite-horizon cost-to-go of one stage: the Riccati recursion iterated on that
    stage's data until it converges, warm-started from the previous call (generated C).

    It runs in the 12 coordinates orthogonal to the quaternion's norm direction (the
    error-state of the attitude): that direction is one no input moves and that the
    dynamics keep (eigenvalue 1 to round-off, 0.99998 with the small rotation an angular
    rate gives it), while the stage cost sees it whenever q != q_d. Over an infinite
    horizon its cost diverges or converges over tens of thousands of steps, and it
    leaks into the gains at 1e-3; perturbations never excite it (M and B are orthogonal
    to q to first order). P = T P_12 T' (`tangent_basis`).

    A cold start (first call, `reset`) iterates until the gain changes by less than
    DARE_TOL (relative) over a chunk (a few hundred steps, 1-3 ms). In flight the fixed
    point moves with the linearisation from cycle to cycle, so more steps per cycle buy
    little: the error of a warm start that runs m steps per cycle settles near
    delta / (1 - rho^(2m)) for a move delta per cycle and a slowest closed-loop mode rho
    (about 0.96 on track-B); one chunk per cycle keeps it at a few delta
    (`tests/test_gains.py` checks it against a cold solve and scipy's DARE).
    `last_change` is the relative change of the gain over the last chunk.
    """

    def __init__(self, chunk_steps: int = DARE_CHUNK_STEPS,
                 state_pattern: np.ndarray | None = None):
        self.chunk_steps = chunk_steps
        self.call = codegen.BufferedCall(codegen.compile_functions(
            [_dare_function(chunk_steps, pattern_key(state_pattern))], f"dare_{chunk_steps}",
            "the infinite-horizon cost-to-go (DARE)", native=True)["dare_steps"])
        self.P0, self.q, self.A, self.B, self.Q, self.R = self.call.inputs  # col-major
        self.P, self._change = self.call.outputs
        self.warm = False
        self.last_change = np.inf
        self.last_steps = 0
        self.failures = 0   # calls that produced a non-finite P (fell back, see __call__)

    def reset(self) -> None:
        self.warm = False

    def __call__(self, A, B, Q, R, x_bar, terminal=None) -> np.ndarray:
        """P (13, 13) for the stage (A, B) with costs (Q, R), linearised at x_bar (13,).
        A cold start begins at `terminal` (the OCP's terminal Hessian: the recursion
        continued past N), or at Q; a warm one at the last result."""
        if not self.warm:
            self.P0[:] = Q if terminal is None else terminal   # symmetric
        else:
            self.P0[:] = self.P
        self.q[0] = x_bar[QUAT]
        self.A[:] = A.T
        self.B[:] = B.T
        self.Q[:] = Q
        self.R[:] = R
        max_chunks = 1 if self.warm else DARE_MAX_CHUNKS_COLD
        self.last_steps = 0
        for _ in range(max_chunks):
            self.call()
            self.last_steps += self.chunk_steps
            self.last_change = float(self._change[0, 0])
            if self.last_change < DARE_TOL or not np.isfinite(self.last_change):
                break
            self.P0[:] = self.P
        if not np.all(np.isfinite(self.P)):
            # never seen; if it happens, this cycle's tubes use the OCP's own terminal
            # Hessian (the paper's gains) and the next cycle starts cold
            self.failures += 1
            self.warm = False
            return (Q if terminal is None else terminal).copy()
        self.warm = True
        return self.P.copy()   # symmetric


def _symmetric(entry, n: int) -> ca.SX:
    """The symmetric n x n SX matrix whose upper triangle is entry(a, b), a <= b."""
    S = ca.SX.zeros(n, n)
    for a in range(n):
        for b in range(a, n):
            S[a, b] = entry(a, b)
            S[b, a] = S[a, b]
    return S


def _riccati_step(n_x: int = NX, pattern: Pattern = None,
                  own_stage: bool = False) -> ca.Function:
    """One backward Riccati step (P, A, B, Q, R) -> (P_prev, K), in SX:
    K = -(R + B'PB)^-1 B'PA, P_prev = Q + A'PA + (B'PA)'K = Q + A'P(A + BK), each
    symmetric matrix built from its upper triangle (Q and R symmetrised); with `pattern`,
    A's entries outside it are left out of every product. With `own_stage`, a sixth input
    R_own and a third output, the stage's own gain against the same P:
    -(R_own + B'PB)^-1 B'PA (`one_step_gains`)."""
    P, A, Q = (ca.SX.sym(n, n_x, n_x) for n in ("P", "A", "Q"))
    B, R = ca.SX.sym("B", n_x, NU), ca.SX.sym("R", NU, NU)
    if pattern is not None:
        rows, cols = np.nonzero(np.reshape(pattern, (n_x, n_x)))
        A_s = ca.project(A, ca.Sparsity.triplet(n_x, n_x, rows.tolist(), cols.tolist()))
    else:
        A_s = A
    PA, PB = ca.mtimes(P, A_s), ca.mtimes(P, B)
    BtPA = ca.mtimes(PB.T, A_s)
    BtPB = _symmetric(lambda a, b: ca.dot(B[:, a], PB[:, b]), NU)
    K = -ca.solve(BtPB + _symmetric(lambda a, b: 0.5 * (R[a, b] + R[b, a]), NU), BtPA)
    P_prev = _symmetric(lambda a, b: 0.5 * (Q[a, b] + Q[b, a]) + ca.dot(A_s[:, a], PA[:, b])
                        + ca.dot(BtPA[:, a], K[:, b]), n_x)
    if not own_stage:
        return ca.Function("riccati_step", [P, A, B, Q, R], [P_prev, K])
    R_own = ca.SX.sym("R_own", NU, NU)
    K_own = -ca.solve(BtPB + _symmetric(lambda a, b: 0.5 * (R_own[a, b] + R_own[b, a]), NU),
                      BtPA)
    return ca.Function("riccati_step", [P, A, B, Q, R, R_own], [P_prev, K, K_own])


@functools.lru_cache(maxsize=8)
def _riccati_function(horizon: int, receding: bool = False, pattern: Pattern = None,
                      own_stage: bool = False) -> ca.Function:
    """The backward recursion as one compiled loop: (P_N, reversed stage data) -> (P, K);
    with `own_stage`, also R_own in and every stage's own gain out; with `receding`, also
    the `receding_gains` of every stage against P_1 (with R_own if `own_stage`)."""
    acc = _riccati_step(NX, pattern, own_stage).mapaccum("riccati", horizon)
    # CasADi names some accumulations after the step instead (N = 10 gives "s_acc10"), and
    # the compiled loop is looked up by name: wrap it so that it is always "riccati".
    acc_in = acc.mx_in()
    loop = ca.Function("riccati", acc_in, acc.call(acc_in), acc.name_in(), acc.name_out())
    name = "riccati" + "_receding" * receding + "_own" * own_stage
    name += "" if pattern is None else "_sparse"
    what = f"the Riccati {'and receding ' * receding}gains for N = {horizon}"
    if not receding:
        return codegen.compile_functions([loop], f"{name}_N{horizon}", what,
                                         native=True)["riccati"]
    args = loop.mx_in()
    P_seq, K, *own = loop(*args)
    P_1 = P_seq[:, (horizon - 2) * NX:(horizon - 1) * NX]
    A, B, R = args[1], args[2], args[5 if own_stage else 4]
    one_step = _one_step_gain().map("receding", "serial", horizon, [0], [])
    f = ca.Function("riccati_receding", args, [P_seq, K, *own, one_step(P_1, A, B, R)])
    return codegen.compile_functions([f], f"{name}_N{horizon}", what,
                                     native=True)["riccati_receding"]


def _one_step_gain() -> ca.Function:
    """(P, A, B, R) -> -(R + B'PB)^-1 B'PA, in SX."""
    P, A = ca.SX.sym("P", NX, NX), ca.SX.sym("A", NX, NX)
    B, R = ca.SX.sym("B", NX, NU), ca.SX.sym("R", NU, NU)
    BtP = ca.mtimes(B.T, P)
    return ca.Function("one_step_gain", [P, A, B, R],
                       [-ca.solve(R + ca.mtimes(BtP, B), ca.mtimes(BtP, A))])


class RiccatiKernel:
    """`riccati_gains` as generated C: the same recursion, about 20x faster than numpy.
    With `receding`, the same call also gives the `receding_gains` (`receding_gains_out`);
    with `own_stage`, the `Remark3.OWN_STAGE` gains of `own_stage_gains` (`own_gains_out`;
    for `receding` in `receding_gains_out`). `state_pattern` (13, 13) bool: where the
    stages' A can be nonzero (`flightctl.model.state_jacobian_pattern`); the products
    skip the rest."""

    def __init__(self, horizon: int, receding: bool = False,
                 state_pattern: np.ndarray | None = None, own_stage: bool = False):
        self.N = N = horizon
        self.receding, self.own_stage = receding, own_stage
        self.call = codegen.BufferedCall(_riccati_function(
            horizon, receding, pattern_key(state_pattern), own_stage))
        P_N, A, B, Q, R, *R_own = self.call.inputs
        self.P_N = P_N                                  # (13, 13), symmetric
        self.A = A.reshape(N, NX, NX)                   # stage N-1-i, transposed
        self.B = B.reshape(N, NU, NX)
        self.Q = Q.reshape(N, NX, NX)
        self.R = R.reshape(N, NU, NU)
        self.R_own = R_own[0].reshape(N, NU, NU) if own_stage else None
        outputs = self.call.outputs
        self.P = outputs[0].reshape(N, NX, NX)  # P_{N-1}, ..., P_0, transposed
        self.K = outputs[1].reshape(N, NX, NU)
        self.K_own = outputs[2].reshape(N, NX, NU) if own_stage else None
        self.K_receding = outputs[-1].reshape(N, NX, NU) if receding else None

    @property
    def receding_gains_out(self) -> np.ndarray:
        """`receding_gains` (N, 4, 13) of the last call."""
        return self.K_receding[::-1].transpose(0, 2, 1).copy()

    @property
    def own_gains_out(self) -> np.ndarray:
        """The own-stage gains (N, 4, 13) of the last call (`own_stage`)."""
        return self.K_own[::-1].transpose(0, 2, 1).copy()

    @property
    def cost_to_go_1(self) -> np.ndarray:
        """P_1 (13, 13) of the last call."""
        return self.P[self.N - 2].T.copy()

    @property
    def cost_to_go_sequence(self) -> np.ndarray:
        """P_1 .. P_{N-1} (N-1, 13, 13) of the last call."""
        return self.P[self.N - 2::-1].transpose(0, 2, 1).copy()

    def __call__(self, A, B, Hx, Hu, active: ActiveSet, varrho: float,
                 own: ActiveSet | None = None) -> np.ndarray:
        """The gains F~ of the recursion; with `own_stage`, `own` regularises R_own."""
        Q, R = regularised_stage_hessians(Hx, Hu, active, varrho)
        self.P_N[:] = Q[self.N]
        self.A[:] = A[::-1].transpose(0, 2, 1)
        self.B[:] = B[::-1].transpose(0, 2, 1)
        self.Q[:] = Q[self.N - 1::-1]
        self.R[:] = R[::-1]
        if self.own_stage:   # without `own`, the own gains are the plain ones
            self.R_own[:] = (R if own is None
                             else regularised_input_hessians(Hu, own, varrho))[::-1]
        self.call()
        return self.K[::-1].transpose(0, 2, 1).copy()


@dataclass
class KKTSensitivity:
    """Blocks of dy/dx_hat: F_{k+i|k} (N, 4, 13), P_{k+i|k} (N+1, 13, 13), the gains, and
    the cost-to-go Hessian at stage 1, -(d lambda_1/d x_hat) P_{k+1|k}^-1 (13, 13)."""

    input_sensitivity: np.ndarray
    state_sensitivity: np.ndarray
    gains: np.ndarray
    cost_to_go_1: np.ndarray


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
    # lambda_1: multiplier of x_1 - A_0 x_0 - B_0 u_0 = 0; stationarity in x_1 makes it
    # -grad V_1(x_1), so d lambda_1/d x_hat = -P_1 P_{k+1|k}
    row = at["eq0"] + NX
    dlam = dy[row:row + NX]
    cost_to_go = -np.linalg.solve(P[1].T, dlam.T).T
    return KKTSensitivity(F, P, gains, 0.5 * (cost_to_go + cost_to_go.T))


def tail_kkt_gains(A, B, Hx, Hu, active: ActiveSet, own: ActiveSet,
                   varrho: float) -> np.ndarray:
    """`own-stage` by the paper's route: the gain of stage i is F_{0|0} of the tail problem
    from x_i (stages i..N), whose stage i has the active set `own` and whose later stages
    `active`; one KKT-LU per stage (a check of the Riccati route, not for flight)."""
    N = A.shape[0]
    gains = np.empty((N, NU, NX))
    for i in range(N):
        mu_u = active.input_multiplier[i:].copy()
        mu_u[0] = own.input_multiplier[i]
        tail = ActiveSet(mu_u, active.state_multiplier[i:],
                         None if active.state_gradient is None else active.state_gradient[i:])
        gains[i] = kkt_lu_gains(A[i:], B[i:], Hx[i:], Hu[i:], tail, varrho).gains[0]
    return gains


def own_stage_gains(setting: TubeGains, route: str, problem: tuple, own: ActiveSet,
                    kernel: RiccatiKernel | None = None) -> np.ndarray:
    """`Remark3.OWN_STAGE`: `problem` (from `tube_gain_problem`) holds every active bound
    (tightened-only ones included) and gives the cost-to-go; stage i's gain leaves out only
    its own tightened-only bounds (`own`, the Remark 3 set). For `receding`, the cost-to-go
    P_1 of that problem and each stage's `own` inputs."""
    A, B, Hx, Hu, active, varrho = problem
    if (route == "riccati" and kernel is not None and kernel.own_stage
            and (kernel.receding or setting is not TubeGains.RECEDING)):
        kernel(*problem, own=own)
        return (kernel.receding_gains_out if setting is TubeGains.RECEDING
                else kernel.own_gains_out)
    if setting is TubeGains.RECEDING:
        if route == "kkt-lu":
            cost_to_go = kkt_lu_gains(*problem).cost_to_go_1
        elif kernel is not None:
            kernel(*problem)
            cost_to_go = kernel.cost_to_go_1
        else:
            cost_to_go = riccati_cost_to_go(*problem)[0]
        return one_step_gains(A, B, Hu, own, varrho, cost_to_go)
    if route == "kkt-lu":
        return tail_kkt_gains(A, B, Hx, Hu, active, own, varrho)
    if kernel is not None:
        kernel(*problem)
        P_next = np.empty((A.shape[0], NX, NX))
        P_next[:-1] = kernel.cost_to_go_sequence
        P_next[-1] = kernel.P_N                 # the regularised terminal Hessian
    else:
        P_next = riccati_cost_to_go(*problem)
    return one_step_gains(A, B, Hu, own, varrho, P_next)


def tube_gain_problem(setting: TubeGains, A, B, Hx, Hu, active: ActiveSet, varrho: float,
                      x_bar, dare: DareKernel | None = None) -> tuple:
    """The gain problem (A, B, Hx, Hu, active, varrho) for `setting`: for `infinite-tail`
    the terminal Hessian is the DARE solution at the last stage (A_{N-1}, B_{N-1}, stage
    costs Hx_{N-1}, Hu_{N-1}, linearised at x_bar_{N-1}); otherwise the QP's own."""
    if setting is TubeGains.INFINITE_TAIL:
        dare = dare or DareKernel()
        N = A.shape[0]
        Hx = with_terminal_hessian(Hx, dare(A[-1], B[-1], Hx[N - 1], Hu[-1], x_bar[N - 1],
                                            terminal=Hx[N]))
    return A, B, Hx, Hu, active, varrho


def stage_gains(setting: TubeGains, route: str, problem: tuple,
                kernel: RiccatiKernel | None = None) -> np.ndarray:
    """Gains (N, 4, 13) the tubes are propagated with, by `route` (riccati | kkt-lu; the
    compiled `kernel` if given) on `problem` (from `tube_gain_problem`)."""
    A, B, _, Hu, active, varrho = problem
    if route == "kkt-lu":
        sens = kkt_lu_gains(*problem)
        gains, cost_to_go = sens.gains, sens.cost_to_go_1
    elif kernel is not None:
        gains = kernel(*problem)
        if setting is TubeGains.RECEDING:
            if kernel.receding:
                return kernel.receding_gains_out
            cost_to_go = kernel.cost_to_go_1
    else:
        gains, cost_to_go = riccati_gains(*problem, with_cost_to_go=True)
    if setting is TubeGains.RECEDING:
        return receding_gains(A, B, Hu, active, varrho, cost_to_go)
    return gains
