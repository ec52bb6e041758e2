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

    Z (N+1, 13, 13 + 4N + 1) stacks [Phi_i | Gamma_i | c_i] to recover the states.
    """

    H: np.ndarray
    g: np.ndarray
    G_x0: np.ndarray
    box_lower: np.ndarray
    box_upper: np.ndarray
    Z: np.ndarray
    C: np.ndarray
    C_x0: np.ndarray
    row_lower: np.ndarray
    row_upper: np.ndarray

    @property
    def Phi(self):
        return self.Z[:, :, :NX]

    @property
    def Gamma(self):
        return self.Z[:, :, NX:-1]

    @property
    def c(self):
        return self.Z[:, :, -1]


def condense(A: np.ndarray, B: np.ndarray, defects: np.ndarray, costs: StageCosts,
             box_lower: np.ndarray, box_upper: np.ndarray,
             rows: PathConstraintRows | None, z_bar: np.ndarray | None) -> CondensedQP:
    """Build the condensed QP from A (N,13,13), B (N,13,4), defects (N,13), the stage costs,
    input bounds on du (N*4,) and optional stage rows on z_{i+1} with z_bar (N,) the guess."""
    N = A.shape[0]
    n_u = N * NU
    Z = np.zeros((N + 1, NX, NX + n_u + 1))
    Z[0, :, :NX] = np.eye(NX)
    for i in range(N):
        Z[i + 1] = A[i] @ Z[i]
        Z[i + 1, :, NX + NU * i:NX + NU * (i + 1)] += B[i]
        Z[i + 1, :, -1] += defects[i]
    flat = Z.reshape(-1, Z.shape[2])
    HZ = np.matmul(costs.Hx, Z).reshape(-1, Z.shape[2])
    M = flat.T @ HZ
    g_stage = costs.gx.reshape(-1) @ flat
    H = M[NX:-1, NX:-1].copy()
    idx = np.arange(N)
    H.reshape(N, NU, N, NU)[idx, :, idx, :] += costs.Hu
    g = g_stage[NX:-1] + M[NX:-1, -1] + costs.gu.reshape(-1)
    G_x0 = M[NX:-1, :NX]
    if rows is None:
        C = np.zeros((0, n_u))
        C_x0 = np.zeros((0, NX))
        lo = hi = np.zeros(0)
    else:
        zrow = Z[1:, 2, :]  # z_{i+1} for stages i = 0..N-1
        C = np.where(rows.active_stage[:, None], zrow[:, NX:-1], 0.0)
        C_x0 = np.where(rows.active_stage[:, None], zrow[:, :NX], 0.0)
        offset = z_bar + zrow[:, -1]
        lo = np.where(rows.active_stage, rows.lower - offset, -INFINITY)
        hi = np.where(rows.active_stage, rows.upper - offset, INFINITY)
    return CondensedQP(H, g, G_x0, box_lower, box_upper, Z, C, C_x0, lo, hi)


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
        self.qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
        self._initialised = False
        self._zero = np.zeros(self.n_u)
        self.problem: CondensedQP | None = None

    def load(self, problem: CondensedQP) -> None:
        """Preparation phase: hand the state-independent part to the solver."""
        args = dict(H=problem.H, g=problem.g, C=problem.C, l=problem.row_lower,
                    u=problem.row_upper, l_box=problem.box_lower, u_box=problem.box_upper)
        if self._initialised:
            self.qp.update(**args, update_preconditioner=True)
        else:
            self.qp.init(**args, A=None, b=None)
            self._initialised = True
        self.problem = problem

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
