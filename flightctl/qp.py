"""The RTI QP (22), condensed onto the inputs and solved with ProxQP (dense, box mode).

Condensing eliminates the states through the linearised dynamics
dx_{i+1} = A_i dx_i + B_i du_i + d_i, d_i = f(x_bar_i, u_bar_i) - x_bar_{i+1}, so that
dx_i = Phi_i dx_0 + Gamma_i du + c_i. It is exact: the condensed QP has the same solution and
the same inequality multipliers as the multiple-shooting QP. Everything that does not depend
on the state estimate is prepared ahead; the feedback phase adds only the dx_0 terms.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import proxsuite

from flightctl.config import QPSettings
from flightctl.model import NU, NX
from flightctl.ocp import PathConstraintRows, StageCosts

INFINITY = 1e20
_PROXQP = proxsuite.proxqp.QPSolverOutput


class SolveStatus(enum.Enum):
    """Outcome of one feedback QP. Only SOLVED yields a command from the QP."""

    SOLVED = "solved"
    MAX_ITER = "max_iter_reached"
    PRIMAL_INFEASIBLE = "primal_infeasible"
    DUAL_INFEASIBLE = "dual_infeasible"
    NOT_RUN = "not_run"
    NON_FINITE = "non_finite"  # the solver returned NaN/inf, or its input held one

    @property
    def ok(self) -> bool:
        return self is SolveStatus.SOLVED


_STATUS = {
    _PROXQP.PROXQP_SOLVED: SolveStatus.SOLVED,
    _PROXQP.PROXQP_MAX_ITER_REACHED: SolveStatus.MAX_ITER,
    _PROXQP.PROXQP_PRIMAL_INFEASIBLE: SolveStatus.PRIMAL_INFEASIBLE,
    _PROXQP.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: SolveStatus.PRIMAL_INFEASIBLE,
    _PROXQP.PROXQP_DUAL_INFEASIBLE: SolveStatus.DUAL_INFEASIBLE,
    _PROXQP.PROXQP_NOT_RUN: SolveStatus.NOT_RUN,
}


@dataclass
class CondensedQP:
    """min 1/2 du' H du + (g + G_x0 dx0)' du  s.t.  box_lower <= du <= box_upper,
    row_lower - C_x0 dx0 <= C du <= row_upper - C_x0 dx0 (one row per stage, z_{i+1}).

    A, B, defects are kept to recover the predicted states from (dx0, du).
    """

    H: np.ndarray
    g: np.ndarray
    G_x0: np.ndarray
    box_lower: np.ndarray
    box_upper: np.ndarray
    C: np.ndarray
    C_x0: np.ndarray
    row_lower: np.ndarray
    row_upper: np.ndarray
    A: np.ndarray
    B: np.ndarray
    defects: np.ndarray

    def states(self, dx0: np.ndarray, du: np.ndarray) -> np.ndarray:
        """dx (N+1, 13) of the linearised dynamics for the initial deviation and inputs."""
        N = self.A.shape[0]
        du = du.reshape(N, NU)
        dx = np.empty((N + 1, NX))
        dx[0] = dx0
        for i in range(N):
            dx[i + 1] = self.A[i] @ dx[i] + self.B[i] @ du[i] + self.defects[i]
        return dx


def condense(A: np.ndarray, B: np.ndarray, defects: np.ndarray, costs: StageCosts,
             box_lower: np.ndarray, box_upper: np.ndarray,
             rows: PathConstraintRows | None, z_bar: np.ndarray | None) -> CondensedQP:
    """Build the condensed QP from A (N,13,13), B (N,13,4), defects (N,13), the stage costs,
    input bounds on du (N*4,) and optional stage rows on z_{i+1} with z_bar (N,) the guess.

    O(N^2) condensing by backward recursions (no dense Gamma' Q Gamma product):
    P_m = Q_m + A_m' P_{m+1} A_m gives H[i, j] = B_i' A_{i+1}' .. A_j' P_{j+1} B_j (i <= j).
    """
    N = A.shape[0]
    n_u = N * NU
    Q = costs.Hx
    # forward: Phi_i = A_{i-1} .. A_0 and the affine part c_i of the free response
    Phi = np.empty((N + 1, NX, NX))
    c = np.empty((N + 1, NX))
    Phi[0], c[0] = np.eye(NX), 0.0
    for i in range(N):
        Phi[i + 1] = A[i] @ Phi[i]
        c[i + 1] = A[i] @ c[i] + defects[i]
    # backward: P_m and sigma_m = sum_{k>=m} Phi(k, m)' (Q_k c_k + gx_k)
    q = np.einsum("kij,kj->ki", Q, c) + costs.gx
    P = np.empty((N + 1, NX, NX))
    sigma = np.empty((N + 1, NX))
    P[N], sigma[N] = Q[N], q[N]
    for m in range(N - 1, 0, -1):
        AtP = A[m].T @ P[m + 1]
        P[m] = Q[m] + AtP @ A[m]
        sigma[m] = q[m] + A[m].T @ sigma[m + 1]
    Y = np.matmul(P[1:], B)                      # (N, 13, 4): P_{j+1} B_j
    H = np.zeros((n_u, n_u))
    X = np.zeros((NX, n_u))                      # columns j >= i hold A_{i+1}'..A_j' Y_j
    for i in range(N - 1, -1, -1):
        if i < N - 1:
            X[:, NU * (i + 1):] = A[i + 1].T @ X[:, NU * (i + 1):]
        X[:, NU * i:NU * (i + 1)] = Y[i]
        H[NU * i:NU * (i + 1), NU * i:] = B[i].T @ X[:, NU * i:]
    H = np.triu(H) + np.triu(H, 1).T
    idx = np.arange(N)
    H.reshape(N, NU, N, NU)[idx, :, idx, :] += costs.Hu
    g = (np.einsum("kxu,kx->ku", B, sigma[1:]) + costs.gu).reshape(-1)
    G_x0 = np.matmul(Y.transpose(0, 2, 1), Phi[1:]).reshape(n_u, NX)
    if rows is None:
        C, C_x0 = np.zeros((0, n_u)), np.zeros((0, NX))
        lo = hi = np.zeros(0)
    else:
        # z-row of Gamma_{i+1} by the forward recursion Gamma_{i+1} = A_i Gamma_i + [B_i]
        zi = ApertureRowIndex
        Gamma = np.zeros((NX, n_u))
        zrow = np.zeros((N, n_u))
        for i in range(N):
            Gamma[:, :NU * i] = A[i] @ Gamma[:, :NU * i]
            Gamma[:, NU * i:NU * (i + 1)] = B[i]
            zrow[i] = Gamma[zi]
        act = rows.active_stage
        C = np.where(act[:, None], zrow, 0.0)
        C_x0 = np.where(act[:, None], Phi[1:, zi, :], 0.0)
        offset = z_bar + c[1:, zi]
        lo = np.where(act, rows.lower - offset, -INFINITY)
        hi = np.where(act, rows.upper - offset, INFINITY)
    return CondensedQP(H, g, G_x0, box_lower, box_upper, C, C_x0, lo, hi, A, B, defects)


ApertureRowIndex = 2  # the path constraint rows act on z


@dataclass
class QPSolution:
    status: SolveStatus
    du: np.ndarray          # (N*4,)
    box_multipliers: np.ndarray  # (N, 4), > 0 upper bound active, < 0 lower bound active
    row_multipliers: np.ndarray  # (N,), same sign convention
    iterations: int


class ProxQPSolver:
    """ProxQP dense with box constraints; iterations bounded, every status checked."""

    def __init__(self, horizon: int, n_rows: int, settings: QPSettings):
        self.n_u = horizon * NU
        self.n_rows = n_rows
        self.qp = proxsuite.proxqp.dense.QP(self.n_u, 0, n_rows, True)
        self.qp.settings.eps_abs = settings.eps_abs
        self.qp.settings.eps_rel = 0.0
        self.qp.settings.max_iter = settings.max_iter
        self.qp.settings.max_iter_in = settings.max_iter_in
        self.qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
        self.settings = settings
        self._initialised = False
        self._zero = np.zeros(self.n_u)
        self.problem: CondensedQP | None = None

    def limit_iterations(self, total: int) -> None:
        """Bound one solve to about `total` ProxQP iterations (inner ones, which is what
        `QPSolution.iterations` counts), never above the configured bound: a real-time
        caller's time budget. A solve that reaches it ends as MAX_ITER (a failed solve)."""
        inner = max(1, min(self.settings.max_iter_in, total))
        self.qp.settings.max_iter_in = inner
        self.qp.settings.max_iter = max(1, min(self.settings.max_iter, total // inner))

    def load(self, problem: CondensedQP) -> None:
        """Preparation phase: hand the state-independent part to the solver."""
        args = dict(H=problem.H, g=problem.g, C=problem.C, l=problem.row_lower,
                    u=problem.row_upper, l_box=problem.box_lower, u_box=problem.box_upper)
        if self._initialised:
            # Successive QPs are alike: the first QP's equilibration serves them all (same
            # closed loop to 1e-6 m, same iterations) and recomputing it costs 0.5 ms.
            self.qp.update(**args, update_preconditioner=False)
        else:
            self.qp.init(**args, A=None, b=None)
            self._initialised = True
        self.problem = problem

    def update_box(self, box_lower: np.ndarray, box_upper: np.ndarray) -> None:
        """Replace the input bounds of the loaded QP (the rest stays)."""
        self.qp.update(l_box=box_lower, u_box=box_upper, update_preconditioner=False)

    def solve(self, dx0: np.ndarray) -> QPSolution:
        """Feedback phase: add the dx0 terms, solve warm-started at du = 0 (the shifted guess)."""
        p = self.problem
        N = self.n_u // NU
        failed = QPSolution(SolveStatus.NON_FINITE, self._zero, np.zeros((N, NU)),
                            np.zeros(self.n_rows), 0)
        if not np.all(np.isfinite(dx0)):
            return failed
        g = p.g + p.G_x0 @ dx0
        if self.n_rows:
            shift = p.C_x0 @ dx0
            self.qp.update(g=g, l=p.row_lower - shift, u=p.row_upper - shift)
        else:
            self.qp.update(g=g)
        self.qp.solve(self._zero, None, None)
        res = self.qp.results
        status = _STATUS.get(res.info.status, SolveStatus.NOT_RUN)
        du = np.array(res.x)
        if status.ok and not np.all(np.isfinite(du)):
            status = SolveStatus.NON_FINITE
        z = np.array(res.z)
        return QPSolution(status, du, z[self.n_rows:].reshape(N, NU), z[:self.n_rows],
                          int(res.info.iter))
