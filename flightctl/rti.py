"""Real-time iteration (Alg. 1) of the multiple-shooting OCP: one Gauss-Newton QP per cycle.

`prepare` linearises around the current guess and hands the QP to the solver; `feedback`
solves it for the state estimate. Between cycles the solution is shifted to serve as the
next guess (and warm start). Tube radii enter `prepare` as tightened input bounds (39).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from flightctl import codegen
from flightctl.affine import AffineFeedback
from flightctl.config import VehicleConfig
from flightctl.deadline import Deadline
from flightctl.envelope import Limit, PathConstraints, PathRows
from flightctl.model import (
    NU,
    NX,
    QUAT,
    continuous_dynamics,
    linearised_step,
    rk4,
    state_jacobian_pattern,
)
from flightctl.ocp import StageCosts, TrackingCost
from flightctl.qp import CondensedQP, ProxQPSolver, QPSolution, SolveStatus, condense
from flightctl.scenario import Scenario

SLACK_TOL = 1e-7  # a soft row's slack above this: the hard QP would have been infeasible
# A solved QP whose largest path-row multiplier exceeds this fraction of the slack penalty c
# is close to where the penalty binds (the exactness rule: c > sum |mu|): the next cycle
# goes to the soft QP at once instead of risking the capped hard attempt (1.3-2.4 ms run to
# its cap on an infeasible QP, ProxQP rarely detects it earlier). Harmless when wrong: the
# penalty is exact, a feasible QP solved soft gives the hard QP's solution. On the
# aperture the multipliers grow over the 4-6 cycles before the first infeasible one
# (26 -> 115 -> 862 -> infeasible) and stay below 10 in cruise. Once on the soft QP, a
# cycle stays there while its multipliers exceed the lower fraction: an infeasible
# stretch alternates with feasible cycles at 50-100 (measured: a cycle at 76 between two
# infeasible ones ran the next hard attempt to its cap, 3.7 ms).
NEAR_INFEASIBLE_MULTIPLIER = 1e-2
STAY_SOFT_MULTIPLIER = 1e-3


@functools.lru_cache(maxsize=8)
def _compiled_model(vehicle: VehicleConfig, dt_s: float, horizon: int) -> dict:
    step = rk4(continuous_dynamics(vehicle), dt_s, 1, "F")
    lin = linearised_step(step)
    mapped = lin.map(horizon)
    args = mapped.mx_in()
    horizon_lin = ca.Function("F_lin_horizon", args, mapped(*args), ["X", "U", "P"],
                              ["X_next", "A", "B", "M"])
    # The library name need not be unique: codegen keys the cache on the source's hash.
    return codegen.compile_functions([lin, horizon_lin], f"quad_{vehicle.name}_N{horizon}",
                                    f"the {vehicle.name} model for N = {horizon}")


@functools.lru_cache(maxsize=8)
def _state_pattern(vehicle: VehicleConfig, dt_s: float) -> np.ndarray:
    pattern = state_jacobian_pattern(rk4(continuous_dynamics(vehicle), dt_s, 1, "F"))
    pattern.setflags(write=False)
    return pattern


class HorizonLinearisation:
    """x+, A, B, M of the discrete model at every stage of a guess, in one compiled call.
    `state_pattern` (13, 13) bool: where A can be nonzero (`state_jacobian_pattern`)."""

    def __init__(self, vehicle: VehicleConfig, dt_s: float, horizon: int):
        functions = _compiled_model(vehicle, dt_s, horizon)
        self.state_pattern = _state_pattern(vehicle, dt_s)
        self.call = codegen.BufferedCall(functions["F_lin_horizon"])
        self.x_in, self.u_in, self.p_in = self.call.inputs  # (N, 13), (N, 4), (N, 4)
        self.p_in[:] = np.array(vehicle.nominal_params)
        x_next, A, B, M = self.call.outputs
        N = horizon
        self.x_next = x_next                                   # (N, 13)
        self.A = A.reshape(N, NX, NX).transpose(0, 2, 1)        # (N, 13, 13) views
        self.B = B.reshape(N, NU, NX).transpose(0, 2, 1)        # (N, 13, 4)
        self.M = M.reshape(N, NU, NX).transpose(0, 2, 1)        # (N, 13, 4)

    def __call__(self, x_bar: np.ndarray, u_bar: np.ndarray) -> None:
        self.x_in[:] = x_bar[:-1]
        self.u_in[:] = u_bar
        self.call()


@dataclass
class PreparedQP:
    """Everything the feedback phase and the gains need of one QP, frozen at preparation."""

    t_s: float
    x_bar: np.ndarray      # (N+1, 13) linearisation point
    u_bar: np.ndarray      # (N, 4)
    A: np.ndarray          # (N, 13, 13)
    B: np.ndarray          # (N, 13, 4)
    M: np.ndarray          # (N, 13, 4)
    costs: StageCosts
    rows: PathRows
    rho_u: np.ndarray      # (N, 4) tightening applied to the input bounds
    condensed: CondensedQP


class RTI:
    """The RTI core shared by every controller; the tube policy only supplies rho."""

    def __init__(self, scenario: Scenario):
        c, v = scenario.controller, scenario.vehicle
        self.scenario = scenario
        self.N, self.dt_s = c.horizon, c.dt_s
        self.u_min, self.u_max, self.u_hover = v.input_min, v.input_max, v.hover_input
        self.cost = TrackingCost(scenario)
        self.constraint = PathConstraints(
            scenario.envelope if c.envelope else None, self.N,
            scenario.aperture if scenario.kind == "aperture" else None, c.tube_cap_fraction,
            c.task_tube_curvature, c.aperture_lookahead_s)
        # which rows the task tubes tighten: the envelope's by default, the aperture's on
        # `task_tubes` (measured against the untightened aperture in docs/results)
        self.tube_rows = np.array([c.task_tubes if lim is Limit.APERTURE else c.envelope_tubes
                                   for lim in self.constraint.limits])
        self.strict = c.strict
        self.predict_infeasibility = c.qp.predict_infeasibility
        self.reuse_certificate = c.qp.reuse_certificate
        self.pair_certificate = c.qp.pair_certificate
        self.hard_after_slack = c.qp.hard_attempt_after_slack
        self.untightened_soft = c.qp.untightened_soft_after_slack
        self.linearisation = HorizonLinearisation(v, c.dt_s, c.horizon)
        R = self.constraint.n_rows
        self.solver = ProxQPSolver(self.N, self.N * R, c.qp, None if c.strict else c.slack_penalty,
                                   slack_group=np.tile(np.arange(R), self.N) if R else None,
                                   row_sides=tuple(np.tile(side, self.N)
                                                   for side in self.constraint.sides()))
        # `qp.affine_feedback`: the prepared QP's solution map in dx0 (flightctl.affine)
        self.affine = AffineFeedback(self.N, self.N * R, c.qp) if c.qp.affine_feedback else None
        self._affine_stale = False
        self.last_solve_affine = False   # the last `solve` was the map's (no ProxQP)
        # what the plan tracks and the floor it keeps: the scenario's by default; the
        # service's flight phases swap them (flightctl.service.phases)
        self.reference = scenario.reference
        self.stage_floor = None    # t (N,) of x_1..x_N -> floor z (N,) or None
        self.x_bar = np.zeros((self.N + 1, NX))
        self.u_bar = np.full((self.N, NU), self.u_hover)
        self.prepared: PreparedQP | None = None
        self.last_solve_relaxed = False  # the last `solve` needed the nominal bounds
        # per solve of a cycle (the first; the untightened re-solve): its last QP hit
        # infeasibility (needed a slack, its hard attempt failed, or it was close to:
        # NEAR_INFEASIBLE_MULTIPLIER), so this cycle's goes to the soft QP at once
        # (qp.ProxQPSolver.solve), prepared in the preparation phase
        self._soft_next = [False, False]
        self._needed_slack = [False, False]   # ... and the one of this cycle needed a slack
        # per solve of a cycle: whether the last cycle's was infeasible (needed a slack, or a
        # certificate proved it: the first solve; needed a slack: the re-solve, False where
        # none ran). `qp.penalty_escalations` escalates only a QP whose predecessor was not:
        # on track-keep-out 168 of 175 tightened QPs after an infeasible one kept their slack
        # when escalated, 70 of 112 after a feasible one lost it (docs/results/envelope/
        # s14-penalty)
        self._infeasible_last = [False, False]
        self._escalate = [True, True]
        # row multipliers that showed the last tightened QP infeasible (its Farkas
        # certificate, or the soft QP's multipliers where it needed a slack): this cycle's
        # tightened QP is first tested with them (`qp.reuse_certificate`)
        self._certificate: np.ndarray | None = None
        self.linearise_ms = 0.0  # wall time of the last preparation's two parts
        self.qp_build_ms = 0.0

    # -- guess ----------------------------------------------------------------------------
    def reset_guess(self, x0: np.ndarray) -> None:
        """Trivial initial guess (Alg. 1, L1): hold x0 with the hover input."""
        self.x_bar[:] = x0
        self.u_bar[:] = self.u_hover

    def shift(self, x: np.ndarray, u: np.ndarray, stages: float = 1.0) -> None:
        """Guess for the next cycle: the trajectory (x, u) advanced by `stages` (may be
        fractional when the loop period differs from dt), the last stage held."""
        tau_x = np.minimum(np.arange(self.N + 1) + stages, self.N)
        tau_u = np.minimum(np.arange(self.N) + stages, self.N - 1)
        self.x_bar[:] = _interpolate(x, tau_x)
        self.u_bar[:] = _interpolate(u, tau_u)
        self.x_bar[:, QUAT] /= np.linalg.norm(self.x_bar[:, QUAT], axis=1, keepdims=True)

    # -- preparation ----------------------------------------------------------------------
    def prepare(self, t_s: float, rho_u: np.ndarray | None = None,
                state_covariance: np.ndarray | None = None) -> PreparedQP:
        """Linearise at the guess and build the QP for the cycle starting at t_s.

        rho_u (N, 4) tightens the input bounds (39); state_covariance (N, 13, 13) of
        x_{1..N} (Pi W Pi' or zoRO's Sigma) the path rows by their task tubes (10)."""
        N = self.N
        start = time.perf_counter()
        self.linearisation(self.x_bar, self.u_bar)
        lin = self.linearisation
        linearised = time.perf_counter()
        defects = lin.x_next - self.x_bar[1:]
        times = t_s + self.dt_s * np.arange(N + 1)
        ref = self.reference(times)
        self.constraint.stage_floor_m = (None if self.stage_floor is None
                                         else self.stage_floor(times[1:]))
        costs = self.cost.quadratic_model(self.x_bar, self.u_bar, ref)
        rho_u = np.zeros((N, NU)) if rho_u is None else rho_u
        box_lower = (self.u_min + rho_u - self.u_bar).reshape(-1)
        box_upper = (self.u_max - rho_u - self.u_bar).reshape(-1)
        rows = self.constraint.linearise(self.x_bar, state_covariance, self.tube_rows)
        condensed = condense(lin.A, lin.B, defects, costs, box_lower, box_upper, rows,
                             self.x_bar[1:])
        self.solver.load(condensed,
                         soft_next=self._soft_next[0] and self.predict_infeasibility)
        self._affine_stale = True   # `prepare_affine` builds its map
        self.prepared = PreparedQP(t_s, self.x_bar.copy(), self.u_bar.copy(), lin.A.copy(),
                                   lin.B.copy(), lin.M.copy(), costs, rows, rho_u, condensed)
        self.linearise_ms = (linearised - start) * 1e3
        self.qp_build_ms = (time.perf_counter() - linearised) * 1e3
        return self.prepared

    def prepare_affine(self) -> None:
        """`qp.affine_feedback`: the affine map of the QP prepared last (flightctl.affine),
        built once per prepared QP, after the preparation proper (`Controller.prepare` calls
        it: a QP solved right after its preparation, as in `solve_to_convergence` and the
        initial tube iterations, does without and is solved by ProxQP). Not for a QP that
        goes to the soft QP at once (`predict_infeasibility`): it is not solved hard."""
        if self.affine is None or not self._affine_stale:
            return
        self._affine_stale = False
        if not (self._soft_next[0] and self.predict_infeasibility):
            self.affine.prepare(self.prepared.condensed)

    # -- feedback -------------------------------------------------------------------------
    def solve(self, x_hat: np.ndarray, deadline: Deadline | None = None
              ) -> tuple[QPSolution, np.ndarray, np.ndarray]:
        """Feedback phase proper: solve the prepared QP for x_hat (before `deadline`, see
        `flightctl.deadline`; the untightened re-solve builds nothing, only bounds change).

        Returns the QP result, the predicted inputs u (N, 4) and dx0 = x_hat - x_bar_0. A
        tightened QP that fails is solved again untightened (`_solve_untightened`), except
        with `strict` (the paper: such a cycle is a failure). On failure the inputs are the
        prepared guess (the shifted previous solution), never the failed iterate.
        """
        p = self.prepared
        dx0 = align_quaternion(x_hat, p.x_bar[0]) - p.x_bar[0]
        self.last_solve_relaxed = False
        self._escalate = [not v for v in self._infeasible_last]
        self._infeasible_last = [False, False]
        tightened = np.any(p.rho_u > 0.0) or np.any(p.rows.rho > 0.0)
        fallback = tightened and not self.strict
        sol = self._affine_solve(dx0, deadline, fallback)
        self.last_solve_affine = sol is not None
        if sol is not None:
            return sol, p.u_bar + sol.du.reshape(self.N, NU), dx0
        # Soft rows: a slack > 0 says the hard tightened QP is infeasible; as for a failed
        # QP, the tightening must not be what breaks a state constraint (tried: keeping the
        # slacked plan flew ST-MPC into the aperture's wall where the untightened plan
        # passes), so that QP is solved untightened too. A tightened QP is tried hard
        # first; an attempt that fails (not a deadline) proves nothing and the soft
        # tightened QP decides: a slack of zero makes it the hard tightened QP's solution
        # (the penalty is exact), kept with its tubes; a slack > 0 proves the hard one
        # infeasible, and a failed soft solve decides nothing: both go to the untightened
        # QP. Until 9c3599e any failed attempt went to the untightened QP, and failed
        # attempts are not proofs: ProxQP's hard attempt ends max_iter_reached on some
        # feasible QPs (0-1 per aperture flight) and declares feasible ones primal
        # infeasible (eps_primal_inf 1e-4): 67 of the 94 tightened QPs of ST-MPC's nominal
        # track-keep-out flight so declared are feasible (an LP says so), and those cycles
        # flew without their tubes (docs/results/envelope/capped-tightened). But where
        # the failed attempt's row multipliers prove the tightened QP infeasible by more
        # than SLACK_TOL (a Farkas test, `infeasibility_margin`: 55-75 % of the truly
        # infeasible tightened QPs of the aperture's costliest flights), the soft
        # tightened QP could only say so again and is skipped: the same decision, one
        # soft solve (3-6 ms) fewer.
        #   A tightened QP whose predecessor hit infeasibility is solved soft at once
        # instead (`predict_infeasibility`, prepared so), with the same rule, and the
        # untightened QP then changes only the box of the soft QP loaded.
        #   A tightened QP whose predecessor was infeasible (`qp.reuse_certificate`): the
        # predecessor's row multipliers, as they are and shifted by one stage as the
        # horizon is, are a candidate Farkas certificate for it (an infeasible stretch of
        # cycles is one obstacle seen from one stage further on); where one proves it
        # infeasible by more than SLACK_TOL, its hard attempt (1-3 ms to a primal
        # infeasibility declaration or the cap) and the soft QP (3-6 ms, only to find a
        # slack) could only end in the untightened QP, which is solved at once. The same
        # decision, proved, and the soft QP is loaded as the failed attempt would have
        # loaded it, so the flight is the same (docs/results/envelope/certificate-reuse).
        #   Any tightened QP (`qp.pair_certificate`), the first of an infeasible stretch
        # too, which no earlier certificate proves: a Farkas certificate of one or two rows
        # from the QP data alone (`qp.pair_certificate`: the aperture's top early against the
        # floor later, ...), with the same consequence.
        soft_at_once = self._soft_next[0] and self.predict_infeasibility
        proved = None
        escalated_before = self.solver.escalated_solves if self.solver.soft else 0
        if fallback and not soft_at_once and self.solver.soft:
            candidates = ()
            if self.reuse_certificate and self._certificate is not None:
                y, R = self._certificate, self.constraint.n_rows
                candidates = (y, np.concatenate([y[R:], np.zeros(R)]))
            if candidates or self.pair_certificate:
                proved = self.solver.proves_infeasible(dx0, candidates, SLACK_TOL,
                                                       a_priori=self.pair_certificate)
        if proved is not None:
            sol = self.solver.failed(SolveStatus.PRIMAL_INFEASIBLE)
            # as after an attempt proved infeasible (`_solve_soft_aware`)
            self._needed_slack[0] = False
            self._soft_next[0] = self.predict_infeasibility
        else:
            certified_before = self.solver.certified_infeasible
            sol = self._solve_soft_aware(dx0, 0, deadline,
                                         hard_first=None if soft_at_once or not fallback
                                         else True, certify=fallback)
            infeasible = (self._needed_slack[0]
                          or self.solver.certified_infeasible > certified_before)
            proved = sol.row_multipliers.copy() if fallback and infeasible else None
        self._certificate = proved
        relaxed_rows = self._needed_slack[0]
        self._infeasible_last[0] = relaxed_rows or proved is not None
        if self.solver.soft and self.solver.escalated_solves > escalated_before:
            # at most one escalated re-solve per cycle: after the tightened QP's, the
            # untightened re-solve keeps the slack it finds (track-keep-out: the costliest
            # cycles escalated both, 3.1-3.9x the median cycle in excess)
            self._escalate[1] = False
        if (not sol.status.ok or relaxed_rows) and fallback:
            if sol.status is not SolveStatus.DEADLINE:
                # The tightened QP needed a slack: the untightened one, a little wider, is
                # as good as infeasible too (measured on the aperture: zoRO's and ST-MPC's
                # costliest cycles ran its hard attempt to the cap, then the soft QP).
                if relaxed_rows and self.predict_infeasibility:
                    self._soft_next[1] = True
                # nothing to build (only bounds change): the solver's deadline cap decides
                # `qp.untightened_soft_after_slack`: after a slack, the untightened QP's
                # soft QP at once (track-keep-out: its hard attempt ran to the cap, 23-26
                # ProxQP iterations, before the same soft QP; s13-worst-cycle)
                sol = self._solve_untightened(
                    dx0, deadline,
                    hard_first=False if relaxed_rows and self.untightened_soft else None)
                self._infeasible_last[1] = self._needed_slack[1]
        else:
            self._soft_next[1] = False  # a later re-solve starts from the hard QP again
        if not sol.status.ok:
            return sol, p.u_bar.copy(), dx0
        return sol, p.u_bar + sol.du.reshape(self.N, NU), dx0

    def _affine_solve(self, dx0: np.ndarray, deadline: Deadline | None, fallback: bool
                      ) -> QPSolution | None:
        """`qp.affine_feedback`: the prepared QP's solution from its affine map
        (flightctl.affine), in a cycle whose first solve would be a hard attempt (not the
        soft QP at once), and where the map holds at dx0 (else None: `solve` goes on as
        without the option). The map's solution is the QP's exact minimiser, feasible: the
        hard attempt would have solved it (its status SOLVED, the same solution to ProxQP's
        tolerance) and no certificate could prove the QP infeasible (its rows and box are
        met within eps_abs < SLACK_TOL), so the bookkeeping is that of a hard attempt that
        solved. No room for one ProxQP iteration before `deadline`: None (ProxQP's path
        decides, as without the option)."""
        a, s = self.affine, self.solver
        if a is None or not a.usable(s.problem):
            return None
        soft_at_once = self._soft_next[0] and self.predict_infeasibility
        if (soft_at_once if fallback else self._soft_next[0]) or (s.hard is not None
                                                                   and s._hard_stale):
            return None
        cost = (s.hard if s.hard is not None else s).outer_cost
        if deadline is not None and cost.known and not deadline.allows(cost.predicted_s()):
            return None
        sol = a.solve(dx0)
        if sol is None:
            return None
        if s.soft:   # as `_solve_soft_aware` after a hard attempt that solved
            sol.slack = np.zeros(s.n_s)
            self._needed_slack[0] = self._soft_next[0] = False
            if self.predict_infeasibility:
                near = NEAR_INFEASIBLE_MULTIPLIER * s.slack_penalty
                self._soft_next[0] = float(np.abs(sol.row_multipliers).max(initial=0.0)) > near
        self._certificate = None
        self._soft_next[1] = False
        return sol

    def _solve_untightened(self, dx0: np.ndarray, deadline: Deadline | None = None,
                           hard_first: bool | None = None) -> QPSolution:
        """`hard_first` as `_solve_soft_aware`'s (False: the soft QP at once).

        The tightening (39) must never make the QP infeasible by itself (with the
        aperture rows it can: the tightened thrust may not reach the gap in time). So a
        failed tightened QP is solved again with the nominal bounds, as standard MPC would
        solve it this cycle, and the prepared QP becomes that QP (rho = 0), so that the
        gains' active set (Remark 3) and the predicted states match what was solved."""
        p = self.prepared
        q = p.condensed
        p.rho_u = np.zeros_like(p.rho_u)
        q.box_lower = (self.u_min - p.u_bar).reshape(-1)
        q.box_upper = (self.u_max - p.u_bar).reshape(-1)
        if np.any(p.rows.rho > 0.0):  # the rows' own tubes go too: only their bounds change
            p.rows = p.rows.untightened()
            q.set_row_bounds(p.rows.lower, p.rows.upper)
        self.solver.update_box(q.box_lower, q.box_upper)
        sol = self._solve_soft_aware(dx0, 1, deadline, hard_first=hard_first, a_priori=True)
        self.last_solve_relaxed = sol.status.ok
        return sol

    def _solve_soft_aware(self, dx0: np.ndarray, which: int, deadline: Deadline | None,
                          hard_first: bool | None = None, certify: bool = False,
                          a_priori: bool = False) -> QPSolution:
        """`hard_first` None: hard first unless the last solve of this QP needed a slack.
        `certify`: a failed hard attempt whose multipliers prove that the soft QP would
        need a slack above SLACK_TOL is returned as failed (the soft QP is skipped).
        (`qp.hard_attempt_after_slack`: hard first, with the `a_priori` test, always.)
        `a_priori` (with `qp.pair_certificate`): a QP proved infeasible from its data
        (`qp.pair_certificate`) skips the hard attempt, which could only fail, and goes to
        the soft QP at once: the soft QP a failed attempt leads to, the same solution."""
        soft_before = self.solver.soft_solves
        if hard_first is None:
            hard_first = not self._soft_next[which]
            if self.hard_after_slack:
                # `qp.hard_attempt_after_slack`: the QP's own certificate decides, not
                # whether its predecessor needed a slack (aperture-low, N = 25, Q_v 0.05:
                # MPC's and ST-MPC-LQR's costliest cycles were soft QPs solved at once with
                # zero slack, 42-56 ProxQP iterations where the hard QP takes 9-17)
                hard_first, a_priori = True, True
        if (hard_first and a_priori and self.pair_certificate and self.solver.soft
                and self.solver.a_priori_certificate(dx0, SLACK_TOL) is not None):
            hard_first = False
            self.solver.a_priori_certificates += 1
        self.solver.escalate = self._escalate[which]
        sol = self.solver.solve(dx0, deadline, hard_first=hard_first,
                                certify_slack=SLACK_TOL if certify else None)
        if not self.solver.soft:
            return sol
        needed = sol.status.ok and float(sol.slack.max(initial=0.0)) > SLACK_TOL
        self._needed_slack[which] = self._soft_next[which] = needed
        if not needed and self.predict_infeasibility:
            near = (STAY_SOFT_MULTIPLIER if self.solver.soft_solves > soft_before
                    else NEAR_INFEASIBLE_MULTIPLIER) * self.solver.slack_penalty
            self._soft_next[which] = (
                (not sol.status.ok and sol.status is not SolveStatus.DEADLINE)
                or float(np.abs(sol.row_multipliers).max(initial=0.0)) > near)
        return sol

    def predicted_states(self, sol: QPSolution, dx0: np.ndarray) -> np.ndarray:
        """x (N+1, 13) of the solved QP (the prepared guess if it failed); kept out of the
        feedback phase because the command does not need it."""
        p = self.prepared
        if not sol.status.ok:
            return p.x_bar.copy()
        return p.x_bar + p.condensed.states(dx0, sol.du)

    def feedback(self, x_hat: np.ndarray, deadline: Deadline | None = None
                 ) -> tuple[QPSolution, np.ndarray, np.ndarray]:
        """`solve` and `predicted_states` together: (QP result, x (N+1, 13), u (N, 4))."""
        sol, u, dx0 = self.solve(x_hat, deadline)
        return sol, self.predicted_states(sol, dx0), u

    def solve_to_convergence(self, x_hat: np.ndarray, t_s: float, max_iter: int = 50,
                             tol: float = 1e-8, deadline: Deadline | None = None
                             ) -> tuple[QPSolution, np.ndarray, np.ndarray]:
        """Iterate the RTI at a fixed state and time (no shift) until the step is below tol:
        the full Gauss-Newton SQP (Alg. 1, L1 and the RTI-vs-NLP check). With a `deadline`,
        after the first iteration only those predicted to fit run (the RTI converges over
        the next cycles anyway); the result is the last iterate that solved."""
        self.x_bar[0] = x_hat
        done, iteration_s = None, 0.0
        clock = time.perf_counter if deadline is None else deadline.clock
        for k in range(max_iter):
            start = clock()
            if k and deadline is not None and not deadline.allows(2.0 * iteration_s):
                return done
            solved_qp = self.prepared
            self.prepare(t_s)
            sol, x, u = self.feedback(x_hat, deadline if k else None)
            iteration_s = clock() - start
            if sol.status is SolveStatus.DEADLINE and done is not None:
                self.prepared = solved_qp   # the QP `done` solved (gains, predictions)
                return done
            if not sol.status.ok:
                return sol, x, u
            done = (sol, x, u)
            step = max(np.max(np.abs(x - self.x_bar)), np.max(np.abs(u - self.u_bar)))
            self.x_bar[:], self.u_bar[:] = x, u
            self.x_bar[:, QUAT] /= np.linalg.norm(self.x_bar[:, QUAT], axis=1, keepdims=True)
            if step < tol:
                break
        return sol, x, u


def align_quaternion(x: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """x with its quaternion sign chosen in the hemisphere of `reference`'s (q ~ -q)."""
    if np.dot(x[QUAT], reference[QUAT]) < 0:
        x = x.copy()
        x[QUAT] *= -1
    return x


def _interpolate(traj: np.ndarray, tau: np.ndarray) -> np.ndarray:
    lo = np.floor(tau).astype(int)
    hi = np.minimum(lo + 1, len(traj) - 1)
    frac = (tau - lo)[:, None]
    return (1 - frac) * traj[lo] + frac * traj[hi]


__all__ = ["RTI", "PreparedQP", "SolveStatus", "align_quaternion"]
