"""The RTI QP (22), condensed onto the inputs and solved with ProxQP (dense, box mode).

Condensing eliminates the states through the linearised dynamics
dx_{i+1} = A_i dx_i + B_i du_i + d_i, d_i = f(x_bar_i, u_bar_i) - x_bar_{i+1}, so that
dx_i = Phi_i dx_0 + Gamma_i du + c_i. It is exact: the condensed QP has the same solution and
the same inequality multipliers as the multiple-shooting QP. Everything that does not depend
on the state estimate is prepared ahead; the feedback phase adds only the dx_0 terms.
"""

from __future__ import annotations

import dataclasses
import enum
import time
from dataclasses import dataclass

import numpy as np
import proxsuite

from flightctl.config import QPSettings
from flightctl.deadline import Deadline, WorkCost
from flightctl.envelope import PathRows
from flightctl.model import NU, NX
from flightctl.ocp import StageCosts

INFINITY = 1e20
# Z of the slack penalty c s + Z/2 s^2 (acados' z and Z): ProxQP converges poorly on
# variables without curvature (48 ms per solve with Z = 0, 1.3 ms with Z = 1e4 on the
# aperture). Z leaves the penalty exact: its slope at s = 0 is zero.
SLACK_HESSIAN = 1e4
SLACK_MAX = 1e3  # finite: with +inf ProxQP reported feasible soft QPs primal infeasible
# Outer iterations of the hard attempt. Most feasible hard QPs need 1-2, but on the
# aperture approach a fifth of them need 4-20: with a cap of 3 those went to the soft QP
# (8+ iterations and its load), 30-45 of 150 cycles of a nominal aperture flight; with 20,
# 0-2 (feedback CPU per flight -25 %, p99 -35 %, the same flights). An infeasible QP pays
# the cap once per run of infeasible cycles (`RTI`: the next cycle goes soft at once).
HARD_FIRST_MAX_ITER = 20
# Initial proximal penalty mu_in of the soft QP (ProxQP's default_mu_in, default 1e-1). A
# soft QP that needs a slack has row multipliers c + Z s ~ slack_penalty (1e4) where its
# slacks are on; from cold duals the augmented Lagrangian raises them by about 1/mu_in per
# iteration, so the default took 13-60 iterations on the aperture's infeasible QPs. With
# 1e-2: 9-20 (median solve 1.1 -> 0.75 ms on 38 recorded infeasible QPs of MPC and zoRO;
# 1e-3 and 1e-4 took more again, 18 and 22: docs/results/envelope/infeasible-cycles).
# Only the soft QP's start: its solution (eps_abs) is the same.
SOFT_MU_IN = 1e-2
# `qp.retry_declared_infeasible`: ProxQP's primal-infeasibility threshold of the retry of a
# hard attempt it declared infeasible (ProxQP's default, that of the attempt, is 1e-4), whose
# rows are divided by their 2-norms (1e-3 to 4 on the aperture scenes). On 41 LP-feasible
# declared QPs of aperture-low, a fresh ProxQP (own equilibration, at most 20 outer
# iterations) solves 5 with the attempt's settings, 24 with the rows scaled, 36 with the
# rows scaled and 1e-6, 40 with the rows scaled and 1e-8; of the 6 LP-infeasible ones
# none; of all LP-feasible failed attempts of aperture-low, aperture and dive 68-100 %
# per controller
# (docs/results/envelope/s11-worst-cycle, false_declarations.py).
RETRY_EPS_PRIMAL_INF = 1e-8
RETRY_PROOF_SLACK = 1e-7  # flightctl.rti.SLACK_TOL: a proof of a slack above it skips the retry
# `qp.penalty_escalations`: the factor on the slack penalty of a slacked group per escalated
# re-solve; ProxQP's mu_in of that re-solve is SOFT_MU_IN over the square of the factor
# reached (whatever the first soft solve's: ProxQP's 1e-1, or SOFT_MU_IN). The exact
# penalty needs c_k > sum over group k's rows of |mu_j| of the hard minimiser; the soft
# QP's multipliers at a slack are c_k + Z s_k whatever the hard ones are, so c grows
# geometrically. A soft QP's multipliers reach c_k by about 1/mu_in per iteration: on 108
# recorded soft QPs of track-keep-out that need a slack at 1e4, the re-solve at 1e5 from
# the slacked solution took median 46 / 36 / 26 / 26 ProxQP iterations (max 157 / 164 /
# 75 / 80) at mu_in 1e-3 / 1e-4 / 1e-5 / 1e-6, from du = 0 at 1e-4: 54 (max 254)
# (docs/results/envelope/s14-penalty, data/escalation_start.md). 1e-4 (= 1e-2 / 10^2), not
# less: at 1e-5 the recorded QP of tests/test_exact_penalty_keep_out.py ends 4.7e-6 from
# quadprog's hard minimiser instead of 1.7e-7.
PENALTY_ESCALATION = 10.0
_PROXQP = proxsuite.proxqp.QPSolverOutput


class SolveStatus(enum.Enum):
    """Outcome of one feedback QP. Only SOLVED yields a command from the QP."""

    SOLVED = "solved"
    MAX_ITER = "max_iter_reached"
    PRIMAL_INFEASIBLE = "primal_infeasible"
    DUAL_INFEASIBLE = "dual_infeasible"
    NOT_RUN = "not_run"
    NON_FINITE = "non_finite"  # the solver returned NaN/inf, or its input held one
    DEADLINE = "deadline"      # would have run past the cycle's budget (flightctl.deadline)

    def __init__(self, value: str) -> None:
        # `ok` (SOLVED): a plain attribute per member, worked out once; it is read several
        # times a control cycle, and an Enum property cost ~1.5 us a read on the VM
        self.ok = value == "solved"


_STATUS = {
    _PROXQP.PROXQP_SOLVED: SolveStatus.SOLVED,
    _PROXQP.PROXQP_MAX_ITER_REACHED: SolveStatus.MAX_ITER,
    _PROXQP.PROXQP_PRIMAL_INFEASIBLE: SolveStatus.PRIMAL_INFEASIBLE,
    # ProxQP's closest-feasible mode (primal_infeasibility_solving) stays off: it shifts the
    # input box too (rotor limits violated by up to 0.62 on recorded infeasible QPs), in box
    # mode never ends once the box shifts, and declares feasible QPs "closest" (du 0.48 from
    # the hard minimiser); with the bounds as weighted rows 2.3x the soft path's CPU
    # (docs/results/envelope/s14-closest)
    _PROXQP.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: SolveStatus.PRIMAL_INFEASIBLE,
    _PROXQP.PROXQP_DUAL_INFEASIBLE: SolveStatus.DUAL_INFEASIBLE,
    _PROXQP.PROXQP_NOT_RUN: SolveStatus.NOT_RUN,
}


@dataclass
class CondensedQP:
    """min 1/2 du' H du + (g + G_x0 dx0)' du  s.t.  box_lower <= du <= box_upper,
    row_lower - C_x0 dx0 <= C du <= row_upper - C_x0 dx0 (the path rows of stage i on
    x_{i+1}, stage-major: row i * R + r; inert rows are zero with infinite bounds).

    A, B, defects are kept to recover the predicted states from (dx0, du); row_offset
    (N*R,) = G_i (x_bar_{i+1} + c_{i+1}) turns absolute row bounds into bounds on C du.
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
    row_offset: np.ndarray

    def set_row_bounds(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """Replace the absolute row bounds (N, R) (+-INFINITY: no bound); C stays."""
        self.row_lower, self.row_upper = _row_bounds(lower, upper, self.row_offset)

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
             rows: PathRows | None, x_bar_next: np.ndarray | None) -> CondensedQP:
    """Build the condensed QP from A (N,13,13), B (N,13,4), defects (N,13), the stage costs,
    input bounds on du (N*4,) and optional path rows on x_{i+1}, x_bar_next (N, 13) the guess.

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
        lo = hi = offset = np.zeros(0)
    else:
        R = rows.n_rows
        inert = (rows.lower <= -INFINITY / 2) & (rows.upper >= INFINITY / 2)   # (N, R)
        grad = np.where(inert[:, :, None], 0.0, rows.gradient)               # (N, R, 13)
        # rows of Gamma_{i+1} by the forward recursion Gamma_{i+1} = A_i Gamma_i + [B_i]
        Gamma = np.zeros((NX, n_u))
        C = np.zeros((N, R, n_u))
        for i in range(N):
            Gamma[:, :NU * i] = A[i] @ Gamma[:, :NU * i]
            Gamma[:, NU * i:NU * (i + 1)] = B[i]
            C[i, :, :NU * (i + 1)] = grad[i] @ Gamma[:, :NU * (i + 1)]
        C_x0 = np.matmul(grad, Phi[1:])                                     # (N, R, 13)
        offset = np.matmul(grad, (x_bar_next + c[1:])[:, :, None])[:, :, 0].ravel()
        lo, hi = _row_bounds(rows.lower, rows.upper, offset)
        C, C_x0 = C.reshape(N * R, n_u), C_x0.reshape(N * R, NX)
    return CondensedQP(H, g, G_x0, box_lower, box_upper, C, C_x0, lo, hi, A, B, defects,
                       offset)


def infeasibility_margin(problem: CondensedQP, dx0: np.ndarray, y: np.ndarray,
                         slack: float = 0.0) -> float:
    """Farkas test of the hard QP's rows and box with row weights y (any y: ProxQP's row
    multipliers of a failed attempt, which grow along a certificate): for every du in the
    box, y_+'(C du) - y_-'(C du) >= min over the box of (C'y)'du, while the rows, each
    widened by `slack`, allow at most sigma = y_+'(u + slack) - y_-'(l - slack). So
    min_box (C'y)'du > sigma proves that no du in the box meets the rows widened by
    `slack`: the soft QP needs a slack above it. Returns min_box - sigma less a roundoff
    allowance (> 0: proved; components of y on an infinite side are dropped, which
    keeps the test valid)."""
    lo = problem.row_lower - problem.C_x0 @ dx0
    hi = problem.row_upper - problem.C_x0 @ dx0
    has_hi, has_lo = hi < INFINITY / 2, lo > -INFINITY / 2
    yp = np.where(has_hi, np.maximum(y, 0.0), 0.0)
    ym = np.where(has_lo, np.maximum(-y, 0.0), 0.0)
    hi, lo = np.where(has_hi, hi, 0.0), np.where(has_lo, lo, 0.0)
    sigma = yp @ hi - ym @ lo + slack * float(np.sum(yp + ym))
    a = problem.C.T @ (yp - ym)
    low = np.minimum(a * problem.box_lower, a * problem.box_upper)
    scale = (yp @ np.abs(hi) + ym @ np.abs(lo)
             + np.abs(a) @ (np.abs(problem.box_lower) + np.abs(problem.box_upper)))
    return float(low.sum() - sigma - 1e-9 * scale)


# `pair_certificate`: the candidate pairs of rows followed (the most promising by their
# first bound) and the cutting-plane steps per pair. The recorded first cycles of the
# infeasible stretches of 90 grid flights (aperture, aperture-low, dive; ST-MPC, ST-MPC-LQR,
# zoRO) were all proved within 3 steps (60 of 60; 53 within 2, 49 within 1), the later
# cycles 582 of 583; docs/results/envelope/s10-first-cycle.
PAIR_CANDIDATES = 64
PAIR_STEPS = 8
# Projections that try to turn du = 0 into a point that meets every row (then the QP is
# feasible and no pair is searched): of the recorded feasible tightened QPs, du = 0 meets
# the rows of 814 / 1075 (aperture-low) and 852 / 1690 (dive), after up to 5 projections
# 884 and 1315.
FEASIBLE_POINT_REPAIRS = 5


def _repaired_point_meets_the_rows(C: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                                   bl: np.ndarray, bu: np.ndarray, slack: float,
                                   p: np.ndarray) -> bool:
    """Whether p in the box, or p after up to FEASIBLE_POINT_REPAIRS projections onto the
    row it breaks most (then clipped to the box), meets every row widened by `slack`."""
    norm2 = None
    for k in range(FEASIBLE_POINT_REPAIRS + 1):
        value = C @ p
        over = np.maximum(value - upper, lower - value)
        j = int(np.argmax(over))
        if over[j] <= slack:
            return True
        if k == FEASIBLE_POINT_REPAIRS:
            return False
        if norm2 is None:
            norm2 = np.einsum("ij,ij->i", C, C)
        bound = upper[j] if value[j] > upper[j] else lower[j]
        p = np.clip(p - (value[j] - bound) / norm2[j] * C[j], bl, bu)
    return False


def pair_certificate(problem: CondensedQP, dx0: np.ndarray, slack: float = 0.0
                     ) -> np.ndarray | None:
    """A Farkas certificate of one or two rows, from the QP data alone (no solve): row
    weights y for `infeasibility_margin`, or None where none was found (which proves
    nothing). Rows as a_k'du <= b_k (an upper side: C_j, u_j; a lower side: -C_j, -l_j),
    each widened by `slack`.

    - A point of the box that meets every row shows the QP feasible: None. The point is
      du = 0 clipped to the box (the shifted guess), or where that breaks rows by a little
      (active rows, relinearised), the same after up to FEASIBLE_POINT_REPAIRS projections
      onto the most broken row and back into the box: one product with C each. That is
      the test in most cycles.
    - One row: its least value over the box exceeds its bound (an interval test).
    - Two rows i, j: phi(t) = min_box ((1-t) a_i + t a_j)'du - (1-t) b_i - t b_j > 0 for
      some t in [0, 1] proves that no du in the box meets both. phi is concave and piecewise
      linear; the best point of the box for a direction is a tangent line of phi, so phi is
      maximised by cutting planes on t (Kelley's method in one dimension, from the tangents
      at t = 0 and 1, which are the best points of row i and of row j). A pair is followed
      only while its upper bound (the two lines' meeting point) is positive, which needs
      each row broken at the other's best point and one of them broken at the clipped
      du = 0; the PAIR_CANDIDATES with the largest bounds, PAIR_STEPS steps.
    The infeasible tightened QPs of the aperture scenes are infeasible in two rows: the
    aperture's top at an early stage against the floor or the aperture's bottom later
    (thrust too weak within its tubes to dive under the top and then brake), or the tilt at
    two stages. The caller verifies y with `infeasibility_margin` (its roundoff allowance)."""
    C = problem.C
    if C.shape[0] == 0:
        return None
    lower = problem.row_lower - problem.C_x0 @ dx0
    upper = problem.row_upper - problem.C_x0 @ dx0
    bl, bu = problem.box_lower, problem.box_upper
    p0 = np.clip(0.0, bl, bu)
    value = C @ p0
    if _repaired_point_meets_the_rows(C, lower, upper, bl, bu, slack, p0):
        return None
    on = np.any(C != 0.0, axis=1)
    up, dn = on & (upper < INFINITY / 2), on & (lower > -INFINITY / 2)
    a = np.concatenate([C[up], -C[dn]])
    b = np.concatenate([upper[up], -lower[dn]]) + slack
    row = np.concatenate([np.flatnonzero(up), np.flatnonzero(dn)])
    sign = np.concatenate([np.ones(int(up.sum())), -np.ones(int(dn.sum()))])
    spread = np.abs(a) @ (0.5 * (bu - bl))
    centre = a @ (0.5 * (bl + bu))
    least, most = centre - spread - b, centre + spread - b   # of a_k'du - b_k over the box

    def certificate(k: np.ndarray, weight: np.ndarray) -> np.ndarray:
        y = np.zeros(C.shape[0])
        np.add.at(y, row[k], weight * sign[k])
        return y

    k = int(np.argmax(least))
    if least[k] > 0.0:
        return certificate(np.array([k]), np.ones(1))
    broken0 = np.concatenate([value[up], -value[dn]]) - b > 0.0   # at the clipped du = 0
    live = np.flatnonzero(most > 0.0)          # rows that some point of the box breaks
    first = np.flatnonzero((most > 0.0) & broken0)
    if len(first) == 0 or len(live) < 2:
        return None

    def best(rows):                            # argmin over the box of a_k'du
        return np.where(a[rows] > 0.0, bl, bu)

    at_live = a[first] @ best(live).T - b[first, None]    # (F, L): row f at live's best
    at_first = a[live] @ best(first).T - b[live, None]    # (L, F)
    fi, li = np.nonzero((at_live > 0.0) & (at_first.T > 0.0)
                        & (first[:, None] != live[None, :]))
    if len(fi) == 0:
        return None
    i, j = first[fi], live[li]
    # tangents at t = 0 (row i's best point) and t = 1 (row j's): (value at i, value at j)
    left_i, left_j = least[i], at_first[li, fi]
    right_i, right_j = at_live[fi, li], least[j]

    def meet():
        t = (right_i - left_i) / ((left_j - left_i) - (right_j - right_i))
        return t, left_i + t * (left_j - left_i)

    t, bound = meet()
    follow = np.flatnonzero(bound > 0.0)
    if len(follow) > PAIR_CANDIDATES:
        follow = follow[np.argpartition(-bound[follow], PAIR_CANDIDATES - 1)[:PAIR_CANDIDATES]]
    for _ in range(PAIR_STEPS):
        if len(follow) == 0:
            return None
        i, j, t = i[follow], j[follow], t[follow]
        left_i, left_j, right_i, right_j = (v[follow] for v in (left_i, left_j, right_i,
                                                                 right_j))
        ai, aj = a[i], a[j]
        p = np.where(ai + t[:, None] * (aj - ai) > 0.0, bl, bu)
        vi = np.einsum("kn,kn->k", ai, p) - b[i]
        vj = np.einsum("kn,kn->k", aj, p) - b[j]
        phi = (1.0 - t) * vi + t * vj
        m = int(np.argmax(phi))
        if phi[m] > 0.0:
            return certificate(np.array([i[m], j[m]]), np.array([1.0 - t[m], t[m]]))
        rising = vj > vi                       # the new tangent replaces the left one
        left_i, left_j = np.where(rising, vi, left_i), np.where(rising, vj, left_j)
        right_i, right_j = np.where(rising, right_i, vi), np.where(rising, right_j, vj)
        t, bound = meet()
        follow = np.flatnonzero(bound > 0.0)
    return None


def _row_bounds(lower: np.ndarray, upper: np.ndarray, offset: np.ndarray):
    lower, upper = lower.ravel(), upper.ravel()
    return (np.where(lower > -INFINITY / 2, lower - offset, -INFINITY),
            np.where(upper < INFINITY / 2, upper - offset, INFINITY))


@dataclass
class QPSolution:
    status: SolveStatus
    du: np.ndarray          # (N*4,)
    box_multipliers: np.ndarray  # (N, 4), > 0 upper bound active, < 0 lower bound active
    row_multipliers: np.ndarray  # (N*R,) of the path rows, same sign convention
    iterations: int
    slack: np.ndarray | None = None  # (groups,) >= 0 of the soft rows; None for hard rows


class ProxQPSolver:
    """ProxQP dense with box constraints; iterations bounded, every status checked.

    Soft rows (`slack_penalty` c given): each path row j becomes l_j - s_k <= C_j du <= u_j + s_k
    with the slack s_k >= 0 of its group k = slack_group[j] (one group per kind of limit, all
    stages: s_k is the worst violation of limit k over the horizon), and c * sum_k s_k joins
    the cost: an exact penalty (an L-infinity penalty per limit, Nocedal & Wright Thm. 17.3).
    Exactness rule: whenever the hard QP is feasible and, for every group k, c > sum over
    its rows of |mu_j| (the dual norm of the max over stages), the soft QP's minimiser has
    s = 0 and is the hard QP's minimiser. Few slacks keep ProxQP's dense solve cheap (one
    slack per row, 100+ more variables, made it 20-60x slower). The variables are (du, s),
    the rows [C, S] >= l and [C, -S] <= u (only the sides a row can have), and s >= 0 joins
    the box; inputs stay hard.

    Penalty escalation (`qp.penalty_escalations` E > 0): c is a fixed number and the rule
    fails on track-keep-out, whose keep-out rows at the first stages have 2-norms of 2.5e-5
    to 7e-3 (x_1..x_5 hardly move with du): on 27 soft QPs of two ST-MPC flights that HiGHS
    finds feasible and that took a slack at c = 1e4 the hard multipliers sum to 1.1e4-5.1e6
    per keep-out group (their norm-weighted sums, sum |mu_j| |C_j|, 440-5300). So a soft
    solve that ends with a group's slack above RETRY_PROOF_SLACK is judged by its own row
    multipliers (`_proved`, a Farkas test with the rows widened by that slack): proved, the
    hard QP is infeasible and the slack stands; not proved, the soft QP is solved again
    with c_k multiplied by PENALTY_ESCALATION for every slacked group k (the others keep
    theirs), at most E times, each re-solve from the slacked solution (du, s) with cold
    duals and a small mu_in (36 ProxQP iterations median on 108 recorded soft QPs with a
    slack, max 164; from du = 0: 54, 254). A truly infeasible QP ends with its slack after at
    most E re-solves; a feasible one whose c_k has passed sum |mu_j| ends with zero slack,
    the hard minimiser. A re-solve that fails (its cap, the deadline) leaves the last slacked
    solution. The next solve starts from c again; the attribute `escalate` (set by `RTI`
    per solve) allows the escalation. The soft QP's multipliers rarely prove infeasibility
    (none of 73 HiGHS-infeasible ones of a track-keep-out flight: they carry the cost's
    gradient), so a QP that stays infeasible pays its E re-solves: `RTI` allows them only
    where the same solve of the last cycle was feasible, and one per cycle.

    Hard first: the soft QP costs 8 ProxQP iterations where the hard one needs 2, so a
    cycle first solves the hard QP with at most HARD_FIRST_MAX_ITER outer iterations; only
    if that does not end SOLVED is the soft QP loaded and solved (or at once, `hard_first`
    False, when the caller expects the hard QP to be infeasible). Both give the same
    solution whenever the hard QP is feasible and c exceeds its multipliers (the penalty is
    exact), so this changes the cost, not the result.
    """

    def __init__(self, horizon: int, n_rows: int, settings: QPSettings,
                 slack_penalty: float | None = None, slack_group: np.ndarray | None = None,
                 row_sides: tuple[np.ndarray, np.ndarray] | None = None,
                 fresh_equilibration: bool = False, row_scaled: bool = False):
        """`row_sides` (has_lower, has_upper) (n_rows,): which sides a soft row can have;
        each needs its own solver row. Default: both. `fresh_equilibration`: every load
        recomputes ProxQP's equilibration (the retry solver of a declared attempt).
        `row_scaled` (hard rows only): ProxQP sees each row and its bounds divided by the
        row's 2-norm (`qp.scaled_hard_attempt`: the hard attempt of a soft solver); the
        loaded problem, its bounds and the returned row multipliers stay unscaled."""
        self.n_u = horizon * NU
        self.n_rows = n_rows
        self.soft = slack_penalty is not None and n_rows > 0
        group = np.zeros(n_rows, int) if slack_group is None else np.asarray(slack_group)
        self.n_s = int(group.max()) + 1 if self.soft else 0
        self._group_matrix = np.zeros((n_rows, self.n_s))
        if self.soft:
            self._group_matrix[np.arange(n_rows), group] = 1.0
        both = np.ones(n_rows, bool)
        self._lower, self._upper = (both, both) if row_sides is None else row_sides
        self.slack_penalty = slack_penalty
        # the current solve's factor on c per group (`qp.penalty_escalations`)
        self._penalty_factor = np.ones(self.n_s)
        self.penalty_escalations = settings.penalty_escalations if self.soft else 0
        # whether a soft solve may be escalated: `RTI` sets it per solve (False after a cycle
        # whose QP of the same kind was infeasible)
        self.escalate = True
        self._escalation_depth = 0     # of the re-solve running
        self._escalated_start: np.ndarray | None = None  # its primal start (du, s)
        self.escalated_solves = 0      # escalated re-solves run (diagnostics) ...
        self.escalated_to_zero = 0     # ... and those that ended with zero slack
        self._row_scaled = row_scaled and not self.soft
        self._row_norm = np.ones(n_rows)
        n = self.n_u + self.n_s
        n_in = int(self._lower.sum() + self._upper.sum()) if self.soft else n_rows
        self.qp = proxsuite.proxqp.dense.QP(n, 0, n_in, True)
        self.qp.settings.eps_abs = settings.eps_abs
        self.qp.settings.eps_rel = 0.0
        self.qp.settings.max_iter = settings.max_iter
        # the soft QP's own inner limit (`qp.soft_max_iter_in`): its deep-slack solves hit
        # max_iter_in outer iteration after outer iteration (the dive: 261 iterations where
        # 50 per outer iteration take 72); the hard attempt keeps max_iter_in, so that an
        # attempt capped at HARD_FIRST_MAX_ITER outer iterations stays as cheap as it was
        self.qp.settings.max_iter_in = (settings.soft_max_iter_in if self.soft
                                        else settings.max_iter_in)
        self.qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
        if self.soft:
            # A soft QP is feasible by construction; with the default 1e-4 ProxQP declared
            # feasible ones (an LP checks them) primal infeasible.
            self.qp.settings.eps_primal_inf = 1e-12
            if settings.predict_infeasibility:
                self.qp.settings.default_mu_in = SOFT_MU_IN
        self._fresh_soft_equilibration = ((self.soft and settings.predict_infeasibility)
                                          or fresh_equilibration)
        self._initialised = False
        self._row_pattern: np.ndarray | None = None  # rows not zero at the equilibration
        self.preconditioner_updates = 0   # diagnostics
        self._zero = np.zeros(n)
        self.outer_cost = WorkCost()   # s per outer iteration of this QP, recent worst
        self.problem: CondensedQP | None = None
        self._soft_stale = True
        self._hard_stale = False
        self.soft_solves = 0  # how many times the soft QP itself was solved (diagnostics)
        self.certified_infeasible = 0  # failed hard attempts proved infeasible (diagnostics)
        self.reused_certificates = 0   # ... of them proved by `proves_infeasible`, no attempt
        self.a_priori_certificates = 0  # ... of them by `pair_certificate` (no attempt)
        self.hard = (ProxQPSolver(horizon, n_rows, dataclasses.replace(
            settings, max_iter=min(settings.max_iter, HARD_FIRST_MAX_ITER)),
            row_scaled=settings.scaled_hard_attempt)
            if self.soft else None)
        if self.hard is not None and settings.scaled_hard_attempt:
            self.hard.qp.settings.eps_primal_inf = RETRY_EPS_PRIMAL_INF
        # `qp.retry_declared_infeasible`: the row-scaled hard solver of `_retry_declared`
        self.retry = None
        self.retried = 0          # declared attempts retried (diagnostics) ...
        self.retry_solved = 0     # ... and solved by the retry
        self._pair_before_retry = settings.pair_certificate
        # a retry failed and no hard attempt has solved since: failed retries come in
        # stretches (track-keep-out: the keep-out rows need a slack cycle after cycle)
        self._retry_failed = False
        if self.soft and settings.retry_declared_infeasible:
            self.retry = ProxQPSolver(horizon, n_rows, dataclasses.replace(
                settings, max_iter=min(settings.max_iter, HARD_FIRST_MAX_ITER),
                retry_declared_infeasible=False), fresh_equilibration=True, row_scaled=True)
            self.retry.qp.settings.eps_primal_inf = RETRY_EPS_PRIMAL_INF

    def _extended(self, problem: CondensedQP) -> dict:
        """The QP in the solver's variables: (du) hard, or (du, s) soft."""
        if not self.soft:
            C, lo, hi = problem.C, problem.row_lower, problem.row_upper
            if self._row_scaled:
                norm = np.linalg.norm(C, axis=1)
                self._row_norm = np.where(norm > 0.0, norm, 1.0)
                C, lo, hi = C / self._row_norm[:, None], self._scaled(lo), self._scaled(hi)
            return dict(H=problem.H, g=problem.g, C=C, l=lo, u=hi, l_box=problem.box_lower,
                        u_box=problem.box_upper)
        n_u, n_s = self.n_u, self.n_s
        H = np.zeros((n_u + n_s, n_u + n_s))
        H[:n_u, :n_u] = problem.H
        H[n_u:, n_u:] = SLACK_HESSIAN * np.eye(n_s)
        inert = ~np.any(problem.C != 0.0, axis=1)
        S = np.where(inert[:, None], 0.0, self._group_matrix)
        lo, up = self._lower, self._upper
        C = np.block([[problem.C[lo], S[lo]], [problem.C[up], -S[up]]])
        return dict(H=H, g=self._g(problem.g), C=C, l=self._rows_l(problem.row_lower),
                    u=self._rows_u(problem.row_upper),
                    l_box=np.concatenate([problem.box_lower, np.zeros(n_s)]),
                    u_box=np.concatenate([problem.box_upper, np.full(n_s, SLACK_MAX)]))

    def _scaled(self, bound: np.ndarray) -> np.ndarray:
        """Row bounds as ProxQP sees them (`row_scaled`: divided by the row norms; the
        infinite ones kept)."""
        if not self._row_scaled:
            return bound
        return np.where(np.abs(bound) < INFINITY / 2, bound / self._row_norm, bound)

    def _g(self, g: np.ndarray) -> np.ndarray:
        return (np.concatenate([g, self.slack_penalty * self._penalty_factor]) if self.soft
                else g)

    def _rows_l(self, lower: np.ndarray) -> np.ndarray:
        if not self.soft:
            return self._scaled(lower)
        return np.concatenate([lower[self._lower], np.full(self._upper.sum(), -INFINITY)])

    def _rows_u(self, upper: np.ndarray) -> np.ndarray:
        if not self.soft:
            return self._scaled(upper)
        return np.concatenate([np.full(self._lower.sum(), INFINITY), upper[self._upper]])

    def load(self, problem: CondensedQP, soft_next: bool = False) -> None:
        """Preparation phase: hand the state-independent part to the solver (soft: to the
        hard-first solver; the soft QP is built only in a cycle that needs it).

        `soft_next` (soft rows only): the caller will solve the soft QP at once
        (`solve(hard_first=False)`), so the soft QP is loaded now, off the feedback path,
        and the hard one only if a solve of this QP asks for it."""
        self.problem = problem
        if self.hard is not None:
            self._hard_stale = soft_next
            if soft_next:
                self._load_own(problem)
            else:
                self.hard.load(problem)
                self._soft_stale = True
            return
        self._load_own(problem)

    def _load_own(self, problem: CondensedQP) -> None:
        args = self._extended(problem)
        # Successive QPs are alike: one equilibration serves many (same closed loop to
        # 1e-6 m, same iterations) and recomputing it costs 0.5 ms. But not a row that was
        # zero when it was computed (inert: the aperture's footprint not yet entered, the
        # speed row at hover): its scale is meaningless once the row is on, and ProxQP ran
        # such QPs to the hard-first cap (1.3 ms, then the soft QP, 4.8 ms) where a fresh
        # equilibration solves them in 2 iterations (0.4 ms); the aperture approach's
        # feasible QPs took 30-64 iterations instead of 11-31. So a row that is on now and
        # was zero at the last equilibration makes a new one (about 30 of 150 cycles of
        # an aperture flight; refreshing on every change of the zero rows: 50-80).
        pattern = np.any(args["C"] != 0.0, axis=1)
        stale = self._row_pattern is None or bool(np.any(pattern & ~self._row_pattern))
        # The soft QP is loaded only in cycles that hit infeasibility, far apart: its last
        # equilibration is of another QP (kept, 25-60 iterations on recorded infeasible QPs
        # instead of 9-20 with a fresh one, which costs 0.3 ms).
        stale = stale or self._fresh_soft_equilibration
        if self._initialised:
            self.qp.update(**args, update_preconditioner=stale)
            self.preconditioner_updates += stale
        else:
            self.qp.init(**args, A=None, b=None)
            self._initialised = True
        if stale:
            self._row_pattern = pattern
        self._soft_stale = False

    def update_box(self, box_lower: np.ndarray, box_upper: np.ndarray) -> None:
        """Replace the input bounds of the loaded QP (the rest stays)."""
        if self.hard is not None:
            if not self._hard_stale:
                self.hard.update_box(box_lower, box_upper)
            if self._soft_stale:
                return
        if self.soft:
            box_lower = np.concatenate([box_lower, np.zeros(self.n_s)])
            box_upper = np.concatenate([box_upper, np.full(self.n_s, SLACK_MAX)])
        self.qp.update(l_box=box_lower, u_box=box_upper, update_preconditioner=False)

    def proves_infeasible(self, dx0: np.ndarray, candidates: tuple[np.ndarray, ...],
                          slack: float, a_priori: bool = False) -> np.ndarray | None:
        """Farkas test of the loaded QP with row weights from outside (e.g. the multipliers
        that proved the previous cycle's QP infeasible): the first candidate y with
        `infeasibility_margin` > 0 (no du in the box meets the rows widened by `slack`) is
        returned, and the soft QP is loaded as a failed hard attempt would have loaded it
        (its equilibration serves the later soft QPs: the same flight as without the test);
        None if no candidate proves it. No solve. `a_priori`: where no candidate proves it,
        a certificate of one or two rows from the QP data alone (`pair_certificate`)."""
        y = self._proved(dx0, candidates, slack)
        if y is not None:
            self.reused_certificates += 1
        elif a_priori:
            y = self.a_priori_certificate(dx0, slack)
            self.a_priori_certificates += y is not None
        if y is not None:
            if self.hard is not None and self._soft_stale:
                self._load_own(self.problem)
            self.certified_infeasible += 1
        return y

    def a_priori_certificate(self, dx0: np.ndarray, slack: float) -> np.ndarray | None:
        """`pair_certificate` of the loaded QP, verified (`infeasibility_margin` > 0: no du
        in the box meets the rows widened by `slack`), or None. No solve, no side effect."""
        if self.n_rows == 0:
            return None
        y = pair_certificate(self.problem, dx0, slack)
        if y is None or not infeasibility_margin(self.problem, dx0, y, slack) > 0.0:
            return None
        return y

    def _proved(self, dx0: np.ndarray, candidates: tuple[np.ndarray, ...], slack: float
                ) -> np.ndarray | None:
        """The first y among the candidates, and then among their restrictions to one limit
        (slack group) each, that proves the loaded QP infeasible (`infeasibility_margin`):
        an infeasible QP is mostly infeasible in one limit, and the multipliers of the
        others (their share of the optimality conditions, not of the certificate) can spoil
        the test (aperture-low, the first cycles of infeasible stretches: 20 of 33 ST-MPC
        attempts proved with y, 25 with its restrictions as well)."""
        candidates = [y for y in candidates if y is not None and np.all(np.isfinite(y))]
        for y in candidates:
            if infeasibility_margin(self.problem, dx0, y, slack) > 0.0:
                return y
        if self.n_s > 1:
            for y in candidates:
                for k in range(self.n_s):
                    on = self._group_matrix[:, k] > 0.0
                    if np.any(y[on] != 0.0) and np.any(y[~on] != 0.0):
                        yk = np.where(on, y, 0.0)
                        if infeasibility_margin(self.problem, dx0, yk, slack) > 0.0:
                            return yk
        return None

    def _proved_before_retry(self, dx0: np.ndarray, certify_slack: float | None) -> bool:
        """Whether a QP about to be retried is proved infeasible from its data
        (`pair_certificate`, with `qp.pair_certificate`): then the retry could only fail and
        the soft QP follows at once. Not where the caller certifies (`certify_slack`: a
        tightened QP, which `RTI.solve` has tested so already). On the aperture scenes it
        proves 5 of the 6 LP-infeasible recorded failed attempts (MPC's plain QPs, which
        are not tested before their attempt), none of the others (it is a proof)."""
        if certify_slack is not None or not self._pair_before_retry:
            return False
        return self.a_priori_certificate(dx0, RETRY_PROOF_SLACK) is not None

    def _retry_declared(self, dx0: np.ndarray, deadline: Deadline | None) -> QPSolution:
        """The loaded hard QP once more (`qp.retry_declared_infeasible`), after ProxQP
        declared the hard attempt primal infeasible or ran it to its cap (on the dive, 477
        of 531 recorded failed attempts, 470 of them LP-feasible with iterates meeting the
        rows; the attempt's equilibration is that of an earlier QP, `_load_own`): each row j
        and its bounds divided by
        its 2-norm n_j (the retry solver is `row_scaled`: the same constraints; ProxQP's
        infeasibility test and its equilibration see rows of one magnitude), a fresh
        equilibration and eps_primal_inf
        RETRY_EPS_PRIMAL_INF, from du = 0 with cold duals, at most HARD_FIRST_MAX_ITER outer
        iterations. SOLVED: the hard QP's minimiser (to eps_abs on the scaled rows), its row
        multipliers scaled back (y_j = y~_j / n_j), slack zero. Otherwise it proves nothing
        and the caller solves the soft QP, as without the retry; and until a hard attempt
        solves again no attempt is retried (`_retry_failed`: on track-keep-out, where the
        keep-out rows need a slack cycle after cycle, retries that fail and then the soft
        QP, 186-794 cycles per controller on 10 grid flights, drop to 3-13)."""
        self.retry.load(self.problem)
        self.retried += 1
        sol = self.retry.solve(dx0, deadline)
        if sol.status.ok:
            self.retry_solved += 1
            sol.slack = np.zeros(self.n_s)
        return sol

    def failed(self, status: SolveStatus) -> QPSolution:
        """A solve that did not run or ended with `status`: zero step, zero multipliers."""
        N, m = self.n_u // NU, self.n_rows
        return QPSolution(status, self._zero[:self.n_u], np.zeros((N, NU)), np.zeros(m), 0,
                          np.zeros(self.n_s) if self.soft else None)

    def solve(self, dx0: np.ndarray, deadline: Deadline | None = None,
              hard_first: bool = True, certify_slack: float | None = None) -> QPSolution:
        """Feedback phase: add the dx0 terms, solve warm-started at du = 0 (the shifted guess).

        With a `deadline`, each solve's outer iterations are capped at what fits before it
        (`WorkCost.steps_within`); a solve cut by the cap, or one with no room to start,
        is SolveStatus.DEADLINE. A solve that converges within its cap is the uncapped one.

        `hard_first` False (soft rows only): go to the soft QP at once. The result is the
        same either way (the penalty is exact); the caller skips the hard attempt when it
        expects it to fail (the QP of the previous cycle needed a slack), which saves the
        attempt's iterations in exactly the cycles that cost most.

        A failed hard attempt goes on to the soft QP: it proves nothing (ProxQP declares
        feasible QPs primal infeasible or runs them to its cap), so the soft QP decides
        whether a tightened QP keeps its tubes.
        `certify_slack` s (soft rows only): a failed hard attempt whose row multipliers
        prove (`infeasibility_margin` > 0) that the rows cannot be met even with every
        slack at s is returned as it is, without the soft QP (whose slack would exceed s:
        all the caller wanted to know).
        `qp.penalty_escalations` (class doc): only where the attribute `escalate` is true.
        """
        p = self.problem
        N, m, n_u = self.n_u // NU, self.n_rows, self.n_u
        if not np.all(np.isfinite(dx0)):
            return self.failed(SolveStatus.NON_FINITE)
        hard_iterations = 0
        if self.hard is not None and hard_first:
            if self._hard_stale:    # prepared for the soft QP, asked for the hard one
                self.hard.load(p)
                self._hard_stale = False
            first = self.hard.solve(dx0, deadline)
            if first.status.ok:
                first.slack = np.zeros(self.n_s)
                self._retry_failed = False
                return first
            if first.status is SolveStatus.DEADLINE:
                return self.failed(SolveStatus.DEADLINE)
            if (certify_slack is not None
                    and self._proved(dx0, (first.row_multipliers,), certify_slack) is not None):
                # the soft QP loaded as it would have been for its solve: its equilibration
                # serves the soft QPs of the cycles after it (not loading it moved flights
                # by up to 2 cm where this one stays within the run-to-run noise)
                if self._soft_stale:
                    self._load_own(p)
                self.certified_infeasible += 1
                return first
            hard_iterations = first.iterations
            if (self.retry is not None
                    and first.status in (SolveStatus.PRIMAL_INFEASIBLE, SolveStatus.MAX_ITER)
                    and not self._retry_failed
                    and not self._proved_before_retry(dx0, certify_slack)):
                again = self._retry_declared(dx0, deadline)
                if again.status.ok:
                    again.iterations += hard_iterations
                    return again
                hard_iterations += again.iterations
                self._retry_failed = again.status is not SolveStatus.DEADLINE
        if self.hard is not None and self._soft_stale:
            self._load_own(p)
        limit = self.qp.settings.max_iter
        # the soft QP's first solve in flight: the hard one's measured cost stands in
        cost = (self.outer_cost if self.outer_cost.known or self.hard is None
                else self.hard.outer_cost)
        cap = limit if deadline is None else cost.steps_within(deadline, limit)
        if cap < 1:
            return self.failed(SolveStatus.DEADLINE)
        g = self._g(p.g + p.G_x0 @ dx0)
        if m:
            shift = p.C_x0 @ dx0
            self.qp.update(g=g, l=self._rows_l(p.row_lower - shift),
                           u=self._rows_u(p.row_upper - shift))
        else:
            self.qp.update(g=g)
        # Cold duals every cycle. Warm duals (ProxQP's WARM_START_WITH_PREVIOUS_RESULT,
        # which also keeps its penalty parameters) took 2 iterations instead of 8 when no
        # slack was needed, but up to 900 instead of at most 71 when the hard QP turned
        # infeasible: the slowest cycles would be the ones that matter.
        self.qp.settings.max_iter = cap
        start_cpu_s = time.thread_time()       # the solve's own cost (flightctl.deadline)
        self.qp.solve(self._zero if self._escalated_start is None else self._escalated_start,
                      None, None)
        self.qp.settings.max_iter = limit
        self.soft_solves += self.soft
        res = self.qp.results
        per_outer_s = (time.thread_time() - start_cpu_s) / max(1, res.info.iter_ext)
        status = _STATUS.get(res.info.status, SolveStatus.NOT_RUN)
        if status is SolveStatus.MAX_ITER:
            if cap < limit:
                status = SolveStatus.DEADLINE
            self.outer_cost.add_cut(per_outer_s)
        else:
            self.outer_cost.add(per_outer_s)
        x = np.array(res.x)
        if status.ok and not np.all(np.isfinite(x)):
            status = SolveStatus.NON_FINITE
        z = np.array(res.z)
        if self.soft:
            n_lo = int(self._lower.sum())
            m_rows = n_lo + int(self._upper.sum())
            rows = np.zeros(m)
            rows[self._lower] += z[:n_lo]
            rows[self._upper] += z[n_lo:m_rows]
        else:
            m_rows, rows = m, z[:m]
            if self._row_scaled:
                rows = rows / self._row_norm
        slack = np.maximum(x[n_u:], 0.0) if self.soft else None
        sol = QPSolution(status, x[:n_u], z[m_rows:m_rows + n_u].reshape(N, NU), rows,
                         hard_iterations + int(res.info.iter), slack)
        if (self.soft and self._escalation_depth < self.penalty_escalations and status.ok
                and (self.escalate or self._escalation_depth)):
            sol = self._escalated(dx0, deadline, sol)
        return sol

    def _escalated(self, dx0: np.ndarray, deadline: Deadline | None, sol: QPSolution
                   ) -> QPSolution:
        """`qp.penalty_escalations` (class doc): `sol`, the soft solution with the penalty
        factors of this depth, or where it has a slack that its multipliers do not prove
        needed, the re-solve with the slacked groups' penalties PENALTY_ESCALATION x higher
        (itself escalated up to the limit)."""
        slacked = sol.slack > RETRY_PROOF_SLACK
        if (not np.any(slacked)
                or self._proved(dx0, (sol.row_multipliers,), RETRY_PROOF_SLACK) is not None):
            return sol
        base_mu_in = self.qp.settings.default_mu_in
        factor = self._penalty_factor.copy()
        try:
            self._penalty_factor = np.where(slacked, factor * PENALTY_ESCALATION, factor)
            self.qp.settings.default_mu_in = (
                SOFT_MU_IN / float(self._penalty_factor.max()) ** 2)
            self.escalated_solves += 1
            self._escalation_depth += 1
            self._escalated_start = np.concatenate([sol.du, sol.slack])
            again = self.solve(dx0, deadline, hard_first=False)
        finally:
            self._escalated_start = None
            self._escalation_depth -= 1
            self._penalty_factor = factor
            self.qp.settings.default_mu_in = base_mu_in
        if not again.status.ok:
            sol.iterations += again.iterations
            return sol
        again.iterations += sol.iterations
        self.escalated_to_zero += self._escalation_depth == 0 and not np.any(
            again.slack > RETRY_PROOF_SLACK)
        return again
