"""Affine feedback (`qp.affine_feedback`): the prepared QP's solution as an affine function
of the state estimate, worked out in the preparation phase.

The condensed QP (flightctl.qp.CondensedQP) is a multiparametric QP in dx0: its Hessian H,
row matrix C and input box are fixed at preparation, its gradient g + G_x0 dx0 and row
bounds l - C_x0 dx0, u - C_x0 dx0 are affine in dx0. On a fixed active set (box entries at
a bound, rows at a bound), the KKT conditions are a linear system whose right-hand side is
affine in dx0, so the solution du and the multipliers are affine in dx0 as well (the
critical region of that active set; Bemporad et al., "The explicit linear quadratic
regulator for constrained systems", 2002).

`prepare` (preparation phase, after the command was sent) solves the QP at the predicted
dx0 (0: the prepared linearisation point x_bar_0 is the plan's prediction of the next
state) with its own ProxQP instance (the feedback solver's state is not touched), takes
the active set of that solution, factorises the KKT system of that set once and stores
du, the multipliers and the row values as affine maps of dx0. `solve` (feedback phase)
evaluates the maps at the measured dx0 (a few matrix-vector products) and checks the
optimality conditions the active set leaves open: every box entry and row primal feasible
and every active multiplier of the right sign, within `qp.eps_abs`. Where both hold, the
result is the exact minimiser of the QP (the KKT conditions hold, the QP is strictly
convex), the solution ProxQP converges to; otherwise (the active set changed) it returns
None and the caller falls through to the ProxQP path as without the option.
"""

from __future__ import annotations

import warnings

import numpy as np
import proxsuite
import scipy.linalg

from flightctl.config import QPSettings
from flightctl.model import NU
from flightctl.qp import INFINITY, CondensedQP, QPSolution, SolveStatus

# a ProxQP multiplier above this (absolute) marks a constraint of the active set taken
# from the preparation's solution; the KKT solve on that set is then checked exactly
ACTIVE_MULTIPLIER = 1e-9
# active-set steps in the preparation from a guess that does not hold at dx0 = 0, before
# ProxQP is asked for the active set
PREPARE_STEPS = 5


def _solve(K: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """K x = rhs (K symmetric); an ill-conditioned K (a degenerate active set: rows
    dependent on each other and the fixed inputs) raises LinAlgWarning: no map from it."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", scipy.linalg.LinAlgWarning)
        return scipy.linalg.solve(K, rhs, assume_a="sym", check_finite=False)


def _kkt_matrix(H: np.ndarray, C_active: np.ndarray, free: np.ndarray) -> np.ndarray:
    """The KKT matrix [[H_ff, C_af'], [C_af, 0]] of the free inputs and the active rows."""
    n_f, n_r = len(free), len(C_active)
    K = np.zeros((n_f + n_r, n_f + n_r))
    K[:n_f, :n_f] = H[np.ix_(free, free)]
    K[n_f:, :n_f] = C_active[:, free]
    K[:n_f, n_f:] = C_active[:, free].T
    return K


class AffineFeedback:
    """The affine solution map of one prepared QP (see the module's docstring).

    The active set is first guessed from the previous QP's (shifted by one stage, as the
    RTI shifts its guess between cycles; the last stage keeps its own); where that guess
    does not give the solution at dx0 = 0, up to PREPARE_STEPS active-set steps from it;
    only where those do not end at the solution does ProxQP solve the QP there.

    Counters (diagnostics): `prepared` QPs whose active set gave a verified affine map
    (`guessed` of them from the shifted active set, `stepped` after active-set steps from
    it, both without ProxQP), `unprepared` ones where
    it did not (ProxQP at dx0 = 0 failed, a singular KKT system, or the map at dx0 = 0
    broke the conditions), `accepted` feedback solves taken from the map,
    `rejected_primal` / `rejected_dual` ones that fell through because a box entry or row
    would be violated / an active multiplier changed sign."""

    def __init__(self, horizon: int, n_rows: int, settings: QPSettings):
        self.N, self.n_u, self.n_rows = horizon, horizon * NU, n_rows
        self.R = n_rows // horizon if horizon else 0
        self.tol = settings.eps_abs
        self.settings = settings
        self.problem: CondensedQP | None = None
        self._bounds: tuple | None = None
        self._signs: tuple[np.ndarray, np.ndarray] | None = None  # of the last map built
        self.steps = settings.affine_feedback_steps
        self.prepared = self.guessed = self.stepped = self.unprepared = 0
        self._built: CondensedQP | None = None   # the QP the stored map was built for
        self.accepted = self.rejected_primal = self.rejected_dual = 0
        self.corrected = 0   # ... of the rejected ones, solved by the active-set steps
        self._ok = False

    def _proxqp(self, p: CondensedQP) -> tuple[np.ndarray, np.ndarray] | None:
        """Active set (box sign, row sign: +1 upper, -1 lower, 0 inactive) of ProxQP's
        solution at dx0 = 0, from an instance of its own (cold, fresh equilibration)."""
        m = self.n_rows
        qp = proxsuite.proxqp.dense.QP(self.n_u, 0, m, True)
        qp.settings.eps_abs = self.settings.eps_abs
        qp.settings.eps_rel = 0.0
        qp.settings.max_iter = self.settings.max_iter
        qp.settings.max_iter_in = self.settings.max_iter_in
        qp.init(p.H, p.g, None, None, p.C if m else None, p.row_lower if m else None,
                p.row_upper if m else None, p.box_lower, p.box_upper)
        qp.solve()
        if qp.results.info.status != proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED:
            return None
        z = np.asarray(qp.results.z)
        return (np.sign(z[m:m + self.n_u]) * (np.abs(z[m:m + self.n_u]) > ACTIVE_MULTIPLIER),
                np.sign(z[:m]) * (np.abs(z[:m]) > ACTIVE_MULTIPLIER))

    def _shifted(self) -> tuple[np.ndarray, np.ndarray]:
        box, rows = self._signs
        box = np.concatenate([box[NU:], box[-NU:]])
        if self.R:
            rows = np.concatenate([rows[self.R:], rows[-self.R:]])
        return box, rows

    def prepare(self, problem: CondensedQP) -> bool:
        """Build the affine map of `problem` around dx0 = 0. Returns whether it is usable."""
        self.problem, self._ok = problem, False
        self._bounds = (problem.box_lower, problem.box_upper, problem.row_lower,
                        problem.row_upper)
        if self._signs is not None and self._build(problem, *self._shifted()):
            self.guessed += 1
        elif self._signs is not None and self._stepped(problem):
            self.stepped += 1
        else:
            signs = self._proxqp(problem)
            if signs is None or not self._build(problem, *signs):
                self.unprepared += 1
                return False
        self.prepared += 1
        self._ok = True
        return True

    def _stepped(self, problem: CondensedQP) -> bool:
        """The guess's map (just built) did not hold at dx0 = 0: up to PREPARE_STEPS
        active-set steps there from it, and the map of the set they end with."""
        if self._built is not problem:
            return False
        found = self._corrected(np.zeros(problem.G_x0.shape[1]), PREPARE_STEPS)
        return found is not None and self._build(problem, *found[1])

    def _build(self, p: CondensedQP, box_sign: np.ndarray, row_sign: np.ndarray) -> bool:
        """The map of the active set (box_sign, row_sign), if it holds at dx0 = 0."""
        n, tol, m = self.n_u, self.tol, self.n_rows
        box_up, box_lo = box_sign > 0, box_sign < 0
        row_up = (row_sign > 0) & (p.row_upper < INFINITY / 2)
        row_lo = (row_sign < 0) & (p.row_lower > -INFINITY / 2)
        rows = np.flatnonzero(row_up | row_lo)
        free = np.flatnonzero(~(box_up | box_lo))
        fixed = np.flatnonzero(box_up | box_lo)
        n_f, n_r = len(free), len(rows)
        if n_r > n_f:
            return False
        u_fixed = np.where(box_up, p.box_upper, p.box_lower)[fixed]
        # KKT on the free inputs and the active rows; right-hand side [r0, R1] (dx0 terms)
        H, Cr = p.H, p.C[rows]
        K = _kkt_matrix(H, Cr, free)
        nx = p.G_x0.shape[1]
        rhs = np.empty((n_f + n_r, 1 + nx))
        rhs[:n_f, 0] = -(p.g[free] + H[np.ix_(free, fixed)] @ u_fixed)
        rhs[:n_f, 1:] = -p.G_x0[free]
        bound = np.where(row_up[rows], p.row_upper[rows], p.row_lower[rows])
        rhs[n_f:, 0] = bound - Cr[:, fixed] @ u_fixed
        rhs[n_f:, 1:] = -p.C_x0[rows]
        try:
            sol = _solve(K, rhs)
        except (np.linalg.LinAlgError, ValueError, scipy.linalg.LinAlgWarning):
            return False
        if not np.all(np.isfinite(sol)):
            return False
        # du(dx0) = du0 + D dx0, the fixed entries at their bounds
        du = np.zeros((n, 1 + nx))
        du[fixed, 0] = u_fixed
        du[free] = sol[:n_f]
        zr = sol[n_f:]
        # box multipliers of the fixed entries from stationarity:
        # z_box = -(H du + g + G_x0 dx0 + C' z_rows)
        zb = -(H[fixed] @ du + Cr.T[fixed] @ zr)
        zb[:, 0] -= p.g[fixed]
        zb[:, 1:] -= p.G_x0[fixed]
        # one stacked map y = y0 + Y dx0 of everything the check needs, with its bounds:
        # du (the free entries in the box), the rows' values C du + C_x0 dx0 within their
        # absolute bounds, the fixed entries' and active rows' multipliers of their sign
        on = np.flatnonzero((p.row_lower > -INFINITY / 2) | (p.row_upper < INFINITY / 2))
        rv = p.C[on] @ du
        rv[:, 1:] += p.C_x0[on]
        Y = np.concatenate([du, rv, zb, zr])
        inf = np.inf
        lo = np.concatenate([np.where(box_up | box_lo, -inf, p.box_lower - tol),
                             p.row_lower[on] - tol,
                             np.where(box_up[fixed], -tol, -inf),
                             np.where(row_up[rows], -tol, -inf)])
        hi = np.concatenate([np.where(box_up | box_lo, inf, p.box_upper + tol),
                             p.row_upper[on] + tol,
                             np.where(box_up[fixed], inf, tol),
                             np.where(row_up[rows], inf, tol)])
        self._y0, self._Y = np.ascontiguousarray(Y[:, 0]), np.ascontiguousarray(Y[:, 1:])
        self._lo, self._hi = lo, hi
        self._n_primal = n + len(on)
        self._fixed, self._rows = fixed, rows
        self._n_fixed = len(fixed)
        self._box = np.zeros(n)
        self._row_mult = np.zeros(m)
        self._signs = (box_sign, row_sign)
        self._built = p
        return isinstance(self._evaluate(np.zeros(nx)), QPSolution)

    def usable(self, problem: CondensedQP) -> bool:
        """Whether the map is of `problem` as it is now (the untightened re-solve replaces
        its bounds: then it is not)."""
        b = self._bounds
        return (self._ok and problem is self.problem and problem.box_lower is b[0]
                and problem.box_upper is b[1] and problem.row_lower is b[2]
                and problem.row_upper is b[3])

    def _evaluate(self, dx0: np.ndarray) -> QPSolution | str:
        """The map at dx0, or why it does not hold there ("primal", "dual")."""
        y = self._y0 + self._Y @ dx0
        bad = (y < self._lo) | (y > self._hi)
        if bad.any():
            return "primal" if bad[:self._n_primal].any() else "dual"
        n, k = self.n_u, self._n_primal
        box = self._box.copy()
        box[self._fixed] = y[k:k + self._n_fixed]
        rows = self._row_mult.copy()
        rows[self._rows] = y[k + self._n_fixed:]
        return QPSolution(SolveStatus.SOLVED, y[:n].copy(), box.reshape(-1, NU), rows, 0)

    def solve(self, dx0: np.ndarray) -> QPSolution | None:
        """The QP's solution at dx0 from the map, or None where the map does not hold
        there (or is not prepared): the caller solves the QP as without the option.
        Where the map does not hold, up to `qp.affine_feedback_steps` primal-dual
        active-set steps (`_corrected`) from the map's active set may still find it."""
        if not self._ok or not np.all(np.isfinite(dx0)):
            return None
        sol = self._evaluate(dx0)
        if isinstance(sol, QPSolution):
            self.accepted += 1
            return sol
        if sol == "primal":
            self.rejected_primal += 1
        else:
            self.rejected_dual += 1
        if self.steps:
            found = self._corrected(dx0, self.steps)
            self.corrected += found is not None
            return None if found is None else found[0]
        return None

    def _corrected(self, dx0: np.ndarray, steps: int
                   ) -> tuple[QPSolution, tuple[np.ndarray, np.ndarray]] | None:
        """Primal-dual active-set steps at dx0 (Hintermueller, Ito, Kunisch 2002) from the
        map's active set: entries and rows the candidate breaks join the set (at the
        bound they break), active ones whose multiplier has the wrong sign leave it; the
        KKT system of the new set is solved for this dx0 and checked again, at most
        `steps` times. Accepted only where every optimality condition holds (as for the
        map): then it is the QP's minimiser (returned with its active set); else None
        (ProxQP)."""
        p, tol, n = self.problem, self.tol, self.n_u
        box_sign, row_sign = (v.copy() for v in self._signs)
        y = self._y0 + self._Y @ dx0
        du = y[:n]
        k = self._n_primal
        zb = np.zeros(n)
        zb[self._fixed] = y[k:k + self._n_fixed]
        zr = np.zeros(self.n_rows)
        zr[self._rows] = y[k + self._n_fixed:]
        shift = p.C_x0 @ dx0 if self.n_rows else None
        g = p.g + p.G_x0 @ dx0
        for i in range(steps + 1):
            rv = p.C @ du if self.n_rows else None
            changed = False
            for sign, z, value, lo, hi in (
                    (box_sign, zb, du, p.box_lower, p.box_upper),
                    (row_sign, zr, rv, p.row_lower - shift if self.n_rows else None,
                     p.row_upper - shift if self.n_rows else None)):
                if value is None:
                    continue
                leave = ((sign > 0) & (z < -tol)) | ((sign < 0) & (z > tol))
                up = (sign == 0) & (value > hi + tol)
                dn = (sign == 0) & (value < lo - tol)
                if leave.any() or up.any() or dn.any():
                    changed = True
                    sign[leave] = 0
                    sign[up], sign[dn] = 1, -1
            if not changed:
                return (QPSolution(SolveStatus.SOLVED, du, zb.reshape(-1, NU), zr, 0),
                        (box_sign, row_sign))
            if i == steps:
                break
            step = self._kkt(p, g, shift, box_sign, row_sign)
            if step is None:
                return None
            du, zb, zr = step
        return None

    def _kkt(self, p: CondensedQP, g: np.ndarray, shift: np.ndarray | None,
             box_sign: np.ndarray, row_sign: np.ndarray):
        """(du, box multipliers, row multipliers) of the active set at one dx0 (its terms in
        g and the row shift), or None (more rows than free inputs, singular)."""
        box_up = box_sign > 0
        rows = np.flatnonzero(row_sign != 0)
        free = np.flatnonzero(box_sign == 0)
        fixed = np.flatnonzero(box_sign != 0)
        n_f, n_r = len(free), len(rows)
        if n_r > n_f:
            return None
        u_fixed = np.where(box_up, p.box_upper, p.box_lower)[fixed]
        H, Cr = p.H, p.C[rows]
        K = _kkt_matrix(H, Cr, free)
        rhs = np.empty(n_f + n_r)
        rhs[:n_f] = -(g[free] + H[np.ix_(free, fixed)] @ u_fixed)
        if n_r:
            up = row_sign[rows] > 0
            bound = np.where(up, p.row_upper[rows], p.row_lower[rows])
            if np.any(np.abs(bound) >= INFINITY / 2):
                return None
            rhs[n_f:] = bound - shift[rows] - Cr[:, fixed] @ u_fixed
        try:
            sol = _solve(K, rhs)
        except (np.linalg.LinAlgError, ValueError, scipy.linalg.LinAlgWarning):
            return None
        if not np.all(np.isfinite(sol)):
            return None
        du = np.empty(self.n_u)
        du[fixed], du[free] = u_fixed, sol[:n_f]
        zr = np.zeros(self.n_rows)
        zr[rows] = sol[n_f:]
        zb = np.zeros(self.n_u)
        zb[fixed] = -(H[fixed] @ du + g[fixed] + Cr.T[fixed] @ sol[n_f:])
        return du, zb, zr


__all__ = ["ACTIVE_MULTIPLIER", "AffineFeedback"]
