"""Controllers: one RTI core and four tube policies (Sect. IV-C).

* ``mpc``        standard MPC, rho = 0.
* ``st-mpc``     ST-MPC: KKT gains with the Remark 3 active set, sensitivity tubes (8)-(9).
* ``st-mpc-lqr`` the same gains with no inequality constraints.
* ``zoro``       zoRO (40) with K = F_{0|0} at hover and N_k = M_k W M_k'.

ST-MPC and ST-MPC-LQR propagate their tubes with the gains `tube_gains` chooses
(`flightctl.gains.TubeGains`: the paper's F~ (31), the same with an infinite-horizon tail,
or a receding full-horizon gain per stage).

A cycle is `feedback(x_hat, t)` (solve the prepared QP, return the command) then
`prepare()` (gains, tubes, shift, linearise, next QP); `step` does both.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from flightctl.config import replace_path
from flightctl.deadline import Deadline
from flightctl.estimation import (
    CommandTimeline,
    ParameterEstimator,
    hover_input,
    learned_fraction,
    make_estimator,
)
from flightctl.gains import (
    ActiveSet,
    DareKernel,
    Remark3,
    RiccatiKernel,
    TubeGains,
    model_sensitivity,
    own_stage_gains,
    riccati_gains,
    stage_gains,
    tube_gain_problem,
)
from flightctl.model import NU, NX, hover_state
from flightctl.qp import QPSolution, SolveStatus
from flightctl.rti import RTI, SLACK_TOL, PreparedQP
from flightctl.scenario import Scenario
from flightctl.tubes import TubeKernel, Tubes, cap_radii, sensitivity_tubes, zoro_tubes

CONTROLLER_KINDS = ("mpc", "st-mpc", "st-mpc-lqr", "zoro")
MULTIPLIER_TOL = 1e-7   # |mu| above this counts as active
TIGHTENED_TOL = 1e-9    # an input bound with rho above this is a tightened bound
MAX_SAMPLE_PERIODS = 2.5  # estimator samples span at most this many periods (one RK4 step)


@dataclass
class Prediction:
    """The controller's current plan and tubes.

    x (N+1, 13), u (N, 4) in model units; rho_u (N, 4) the tube radii applied to the next
    QP; gains (N, 4, 13) F~ per stage (F_{k|k} first) or None for standard MPC;
    position_tube (N+1, 3, 3) ellipsoid matrices Pi_r W Pi_r' (zeros for standard MPC).
    """

    x: np.ndarray
    u: np.ndarray
    status: SolveStatus
    rho_u: np.ndarray
    gains: np.ndarray | None
    position_tube: np.ndarray
    qp_iterations: int = 0
    capped_radii: int = 0
    slack: np.ndarray | None = None     # (R,) >= 0: worst violation of each limit over
    #                                     the plan (soft rows; None with strict)
    rho_h: np.ndarray | None = None     # (N, R) task tubes applied to the rows of that QP
    row_labels: tuple[str, ...] = ()    # (R,) names of the path rows (flightctl.envelope)
    p_hat: np.ndarray | None = None         # (4,) parameters of the prediction model
    param_weight: np.ndarray | None = None  # (4, 4) W of the tubes


@dataclass
class PhaseTimes:
    """Wall time of the phases of the last cycle, ms; preparation is the whole phase
    (gains, tubes, shift, linearisation, QP build)."""

    feedback: float = 0.0
    preparation: float = 0.0
    gains: float = 0.0
    tubes: float = 0.0
    linearise: float = 0.0
    qp_build: float = 0.0
    estimation: float = 0.0


@dataclass
class Diagnostics:
    cycles: int = 0
    solver_failures: int = 0
    consecutive_failures: int = 0
    capped_radii: int = 0
    relaxed_solves: int = 0   # tightened QP failed, the nominal-bound QP solved (RTI.solve)
    slack_cycles: int = 0     # cycles whose soft rows needed a slack > SLACK_TOL
    max_slack: float = 0.0    # largest slack of any row in any cycle
    max_row_multiplier: float = 0.0  # largest sum over stages of |mu| of a limit held with
    #                                  zero slack: the exact penalty needs slack_penalty above
    model_changes: int = 0    # preparations whose estimate moved the model enough to
    #                           re-converge the tightened QP (estimation.model_change_*)
    failure_statuses: dict = field(default_factory=dict)


class Controller:
    """RTI MPC with a tube policy. Inputs u are model units (see `flightctl.model`)."""

    def __init__(self, kind: str, scenario: Scenario, period_s: float | None = None):
        if kind not in CONTROLLER_KINDS:
            raise ValueError(f"unknown controller '{kind}' (one of {', '.join(CONTROLLER_KINDS)})")
        self.kind = kind
        self.scenario = scenario
        cfg = scenario.controller
        self.N = cfg.horizon
        self.period_s = cfg.dt_s if period_s is None else period_s
        self.rti = RTI(scenario)
        self.param_weight = np.square(cfg.param_deviation_max)
        v = scenario.vehicle
        self.rho_cap = cfg.tube_cap_fraction * min(v.hover_input - v.input_min,
                                                   v.input_max - v.hover_input)
        self.gain_route = cfg.gains
        self.tube_gains = TubeGains(cfg.tube_gains)
        self.remark3 = Remark3(cfg.remark3)
        pattern = self.rti.linearisation.state_pattern
        self.riccati = (RiccatiKernel(self.N, receding=self.tube_gains is TubeGains.RECEDING,
                                      state_pattern=pattern,
                                      own_stage=self.remark3 is Remark3.OWN_STAGE
                                      and kind == "st-mpc")
                        if kind != "mpc" and cfg.gains == "riccati" else None)
        sensitivity = kind in ("st-mpc", "st-mpc-lqr")
        self.dare = (DareKernel(state_pattern=pattern) if sensitivity
                     and self.tube_gains is TubeGains.INFINITE_TAIL else None)
        self.tube_kernel = (TubeKernel(self.N, state_pattern=pattern) if sensitivity
                            else None)
        # the task tubes' own gains (`_task_covariance`): only own-stage ST-MPC differs
        self._task_tubes_all_stages = (kind == "st-mpc" and self.remark3 is Remark3.OWN_STAGE
                                       and cfg.task_tube_gains == "all-stages")
        self.diagnostics = Diagnostics()
        self.times = PhaseTimes()
        self.prediction: Prediction | None = None
        self._rho_u = np.zeros((self.N, NU))
        self._state_covariance = None  # (N, 13, 13) of x_{1..N}: the task tubes' matrix
        self._solution: tuple[QPSolution, np.ndarray, np.ndarray] | None = None
        self._t_next = 0.0
        self._dx0 = np.zeros(NX)
        self.zoro_gain = self._hover_gain() if kind == "zoro" else None
        # (A, B, Hx, Hu, active set, varrho) of the last gain computation, for checks
        self.last_gain_problem: tuple | None = None
        self._remark3_active: ActiveSet | None = None   # own-stage ST-MPC (`_gains`)
        # Online estimation of p (beside the tube policy, set by `use_estimator`): the
        # last feedback's (x, u, measured at, u effective from), the commands in effect
        # between estimates, and the factor L of W = L L'.
        self.estimator: ParameterEstimator | None = None
        self.param_factor: np.ndarray | None = None
        self._fed: tuple[np.ndarray, np.ndarray, float, float] | None = None
        self.timeline = CommandTimeline(MAX_SAMPLE_PERIODS * self.period_s)
        # `estimation.first_sample_feedback`: samples the estimator has taken, how many
        # the prepared QP's tubes saw, what its tubes came from (the QP solved before it and
        # its gains), and whether this cycle's sample was taken in the feedback phase
        self._samples = 0
        self._qp_samples = 0
        self._tube_source: tuple[PreparedQP, np.ndarray, int] | None = None
        self._sampled_in_feedback = False
        # the loop times the estimator's samples itself (`observed`: the service), so the
        # feedback's own time is not the samples' clock (first_sample_feedback stays off)
        self.samples_timed_by_loop = False
        # `hold_estimate`: the estimator takes no more samples (coverage's rollouts)
        self.estimate_held = False

    # -- Alg. 1, L1-L4 ---------------------------------------------------------------------
    def initialize(self, x0: np.ndarray, t0: float, max_iter: int = 50,
                   deadline: Deadline | None = None) -> None:
        """Solve the OCP at x0 without tubes (Gauss-Newton, at most `max_iter` iterations),
        compute the tubes, and prepare the first QP around that solution for x0, t0.

        Each iteration costs about one cycle (~1.5 ms at N = 25): in flight (re-arming,
        failsafe recovery) a small `max_iter` keeps the loop on time; the RTI converges over
        the next cycles anyway. A `deadline` (`flightctl.deadline`) ends the iterations
        early, after the first.
        """
        self.rti.reset_guess(x0)
        if self.dare is not None:
            self.dare.reset()   # re-initialisation is deterministic: a cold DARE
        self.diagnostics.consecutive_failures = 0
        self.estimation_gap()                  # an estimate survives, its samples do not
        sol, x, u = self.rti.solve_to_convergence(x0, t0, max_iter=max_iter,
                                                  deadline=deadline)
        self._solution = (sol, x, u)
        self._t_next = t0
        self._prepare(shift_stages=0.0)
        if self.kind == "st-mpc":
            self._converge_tubes(x0, deadline, self.times.preparation * 1e-3)

    def _converge_tubes(self, x0: np.ndarray, deadline: Deadline | None,
                        preparation_s: float = 0.0, iterations: int | None = None) -> None:
        """ST-MPC, `iterations` times (default `initial_tube_iterations`): solve the
        prepared (tightened) QP at x0 and prepare again at the same time, gains and tubes
        from that solution.

        Why: L1 converges the OCP without tubes (rho = 0) and L2 takes the gains from its
        active set, in which no bound is active only because of the tightening, so Remark
        3 (either setting) has nothing to leave out: every bound the plan saturates counts,
        the gains of those stages are zero, and the tubes of the first QP are those of
        another problem (at track-A's start, two rotors at their bounds for 0.5 s: 26
        capped radii, 17 and 5 after one and two of these iterations). And that first QP
        is the tightened problem one Gauss-Newton step from the untightened optimum. The
        iterations give the first command a converged tightened problem and the tubes of
        its own active set, as every later cycle has. Nothing is sent and no estimator
        sample is taken; with a `deadline` only iterations predicted to fit run (as in
        `solve_to_convergence`; the first predicted from `preparation_s`, L2-L4's time), and
        a failed solve keeps the QP prepared last. ST-MPC-LQR's and
        zoRO's gains use no active set: they keep L1-L4 as the paper has it
        (docs/results/estimation/maxdev_points.md has their figures with the iterations)."""
        x0 = np.asarray(x0, dtype=float)
        clock = time.perf_counter if deadline is None else deadline.clock
        iteration_s = preparation_s
        if iterations is None:
            iterations = self.scenario.controller.initial_tube_iterations
        for _ in range(iterations):
            if deadline is not None and not deadline.allows(2.0 * iteration_s):
                return
            start = clock()
            sol, u_pred, dx0 = self.rti.solve(x0, deadline)
            if not sol.status.ok:   # keep the first QP as L1-L4 prepared it
                return
            self._solution, self._dx0 = (sol, None, u_pred), dx0
            # the radii capped in the tubes this replaces never fly: not counted
            self.diagnostics.capped_radii -= self.prediction.capped_radii
            self._prepare(shift_stages=0.0)
            iteration_s = clock() - start

    @property
    def last_status(self) -> SolveStatus:
        """Status of the last feedback QP (NOT_RUN before the first)."""
        return self._solution[0].status if self._solution else SolveStatus.NOT_RUN

    @property
    def initialized(self) -> bool:
        return self.rti.prepared is not None

    def step(self, x: np.ndarray, t: float) -> np.ndarray:
        """One full cycle: feedback for the state estimate x (13,) at time t, then the
        preparation of the next cycle. Returns the command u (4,) in model units."""
        if not self.initialized:
            self.initialize(x, t)
        u0 = self.feedback(x, t)
        self.prepare()
        return u0

    def feedback(self, x: np.ndarray, t: float, deadline: Deadline | None = None,
                 measured_s: float | None = None) -> np.ndarray:
        """Feedback phase: solve the prepared QP (before `deadline`, else the solve fails as
        SolveStatus.DEADLINE). A failed solve is reported in `prediction.status`; its
        command is the shifted previous solution's first input. `measured_s`: when x was
        measured on the estimates' clock, from a loop that times its samples itself
        (`observed`: the service), so that `estimation.first_sample_feedback` may take
        the first sample here too."""
        start = time.perf_counter()
        if self._first_sample_due(measured_s is not None):
            self._first_sample_feedback(np.asarray(x, dtype=float),
                                        t if measured_s is None else measured_s)
        sol, u_pred, self._dx0 = self.rti.solve(np.asarray(x, dtype=float), deadline)
        d = self.diagnostics
        d.cycles += 1
        d.relaxed_solves += self.rti.last_solve_relaxed
        if sol.status.ok:
            d.consecutive_failures = 0
            if sol.slack is not None and len(sol.slack):
                worst = float(sol.slack.max())
                d.max_slack = max(d.max_slack, worst)
                d.slack_cycles += worst > SLACK_TOL
                held = sol.slack <= SLACK_TOL   # per limit: sum of |mu| over the stages
                mu = np.abs(sol.row_multipliers).reshape(self.N, -1).sum(axis=0)
                if np.any(held):
                    d.max_row_multiplier = max(d.max_row_multiplier, float(mu[held].max()))
        else:
            d.solver_failures += 1
            d.consecutive_failures += 1
            d.failure_statuses[sol.status.value] = d.failure_statuses.get(sol.status.value, 0) + 1
        u0 = np.clip(u_pred[0], self.rti.u_min, self.rti.u_max)
        self._solution = (sol, None, u_pred)  # states filled in by the preparation
        self._fed = (np.array(x, dtype=float), u0, t, t)
        self._t_next = t + self.period_s
        self.times.feedback = (time.perf_counter() - start) * 1e3
        return u0

    def prepare(self, deadline: Deadline | None = None) -> None:
        """Preparation phase for the cycle at t + period (`deadline`: see below).

        With `estimation.model_change_iterations` (ST-MPC), a preparation whose estimate
        moved the prediction model by more than `model_change_threshold` then re-converges
        the new QP at its predicted start state (`_converge_tubes`). Why: the QP just
        prepared is one Gauss-Newton step from a plan of the old model, and its tubes come
        from that plan's active set; at the aperture's saturated start, the estimate's
        first two updates (m_p 0.2 -> 0.216 -> 0.292 kg for a 0.1 kg payload) left the
        tightened QPs flipping their active sets cycle after cycle (rotors 0 <-> u_max),
        then needing the aperture slack and the untightened re-solve, and the vehicle
        reached the gap below its lower edge (docs/results/estimation/heavy-aperture-st-mpc,
        3 of 450 points of the N = 25, Q_v = 0.02 grid; all pass with 2 iterations, but
        on the Q_v = 0.05 grid 2 iterations break 2 points that pass without: the
        active-set/tube iteration is not always contractive, so this is no general fix). The
        tubes still come from the sensitivity with the estimator's W; only the plan they
        are computed around is converged. Nothing is sent and no sample is taken. Each
        iteration costs about a feedback and a preparation (2 iterations: a 23 ms
        preparation median on the loaded bench, prep_time.md there): with a `deadline`, only
        the iterations predicted to fit run (`_converge_tubes`); the service does not pass
        one yet, so the setting is for the sim and campaigns."""
        est_cfg = self.scenario.controller.estimation
        if not (self.kind == "st-mpc" and self.estimator is not None
                and est_cfg.model_change_iterations > 0):
            self._prepare(shift_stages=self.period_s / self.rti.dt_s)
            self._prepare_affine()
            return
        start = time.perf_counter()
        model_before = self.rti.linearisation.p_in[0].copy()
        self._prepare(shift_stages=self.period_s / self.rti.dt_s)
        scale = np.asarray(self.scenario.controller.param_deviation_max, dtype=float)
        moved = (self.rti.linearisation.p_in[0] - model_before) / np.where(scale > 0, scale, 1.0)
        if float(np.linalg.norm(moved)) > est_cfg.model_change_threshold:
            self.diagnostics.model_changes += 1
            self._converge_tubes(self.rti.x_bar[0].copy(), deadline,
                                 (time.perf_counter() - start),
                                 iterations=est_cfg.model_change_iterations)
            self.times.preparation = (time.perf_counter() - start) * 1e3
        self._prepare_affine()

    def _prepare_affine(self) -> None:
        """`qp.affine_feedback`: the prepared QP's affine map (`RTI.prepare_affine`), its
        time counted in the preparation's."""
        if self.rti.affine is None:
            return
        start = time.perf_counter()
        self.rti.prepare_affine()
        self.times.preparation += (time.perf_counter() - start) * 1e3

    # -- internals -------------------------------------------------------------------------
    def _prepare(self, shift_stages: float) -> None:
        """Gains and tubes from the QP just solved (if it was), then the next QP.

        After a failed solve the tubes of the last successful cycle are kept.
        """
        t0 = time.perf_counter()
        self._estimate()
        self._qp_samples = self._samples
        sol, x_pred, u_pred = self._solution
        solved_qp = self.rti.prepared
        if x_pred is None:
            x_pred = self.rti.predicted_states(sol, self._dx0)
            self._solution = (sol, x_pred, u_pred)
        gains, tubes, capped = None, None, 0
        t1 = ts = time.perf_counter()
        self._tube_source = None
        if self.kind != "mpc" and sol.status.ok:
            gains = self._gains(solved_qp, sol)
            t1 = time.perf_counter()
            self._tube_source = (solved_qp, gains, self._tube_shift(shift_stages))
            tubes, capped = self._set_tubes(*self._tube_source)
        t2 = time.perf_counter()
        self.diagnostics.capped_radii += capped
        position_tube = (self._plan_position_tube(tubes, self._tube_source[2])
                         if tubes is not None else np.zeros((self.N + 1, 3, 3)))
        rows = solved_qp.rows
        slack = sol.slack
        self.prediction = Prediction(x_pred, u_pred, sol.status, self._rho_u.copy(), gains,
                                     position_tube, sol.iterations, capped, slack,
                                     rows.rho, rows.labels,
                                     *self._model_params())
        self.rti.shift(x_pred, u_pred, shift_stages)
        self.rti.prepare(self._t_next, self._rho_u, self._state_covariance)
        t3 = time.perf_counter()
        self.times.gains = (t1 - ts) * 1e3
        self.times.tubes = (t2 - t1) * 1e3
        self.times.linearise = self.rti.linearise_ms
        self.times.qp_build = self.rti.qp_build_ms
        self.times.preparation = (t3 - t0) * 1e3

    def active_set(self, qp: PreparedQP, sol: QPSolution,
                   tightened_too: bool = False) -> ActiveSet:
        """Remark 3: keep active constraints except input bounds active only because of the
        tightening (rho > 0), unless `tightened_too`; ST-MPC-LQR keeps none."""
        if self.kind == "st-mpc-lqr":
            return ActiveSet.empty(self.N)
        mu_u = np.abs(sol.box_multipliers)
        keep = (mu_u > MULTIPLIER_TOL) & (tightened_too | (qp.rho_u <= TIGHTENED_TOL))
        R = qp.rows.n_rows
        mu_x = np.abs(sol.row_multipliers).reshape(self.N, R)
        held = mu_x > MULTIPLIER_TOL
        if sol.slack is not None:  # a relaxed limit (s > 0) is not a constraint of the plan
            held &= (sol.slack <= SLACK_TOL)[None, :]
        return ActiveSet(np.where(keep, mu_u, 0.0), np.where(held, mu_x, 0.0),
                         qp.rows.gradient)

    def _gains(self, qp: PreparedQP, sol: QPSolution) -> np.ndarray:
        if self.kind == "zoro":
            return np.broadcast_to(self.zoro_gain, (self.N, NU, NX)).copy()
        own_stage = self.remark3 is Remark3.OWN_STAGE and self.kind == "st-mpc"
        active = self.active_set(qp, sol, tightened_too=own_stage)
        varrho = self.scenario.controller.prox_regularisation
        problem = tube_gain_problem(self.tube_gains, qp.A, qp.B, qp.costs.Hx, qp.costs.Hu,
                                    active, varrho, qp.x_bar, self.dare)
        self.last_gain_problem = problem
        if own_stage:
            # the Remark 3 set: own-stage's other half, and the task tubes' gains
            self._remark3_active = self.active_set(qp, sol)
            return own_stage_gains(self.tube_gains, self.gain_route, problem,
                                   self._remark3_active, self.riccati)
        return stage_gains(self.tube_gains, self.gain_route, problem, self.riccati)

    def _task_covariance(self, qp: PreparedQP, tubes: Tubes, shift: int = 0) -> np.ndarray:
        """Cov (N, 13, 13) of x_{1..N} for the task tubes of the next QP.

        With remark3 own-stage the input tubes come from gains that leave a tightened-only
        bound out of its own stage only; the state tubes those gains give fall short of
        the flown deviations of h (track-low corner: stages 1-12 covered in 0.87-0.96,
        0.91-0.99 with the all-stages gains; tests/test_envelope.py). So with
        `task_tube_gains: all-stages` the state tubes are propagated once more, with the
        Remark 3 gains of the same gain problem (same cost-to-go, every tightened-only bound
        left out at every stage). Where no bound is active only through the tightening,
        both gains are the same and nothing is computed twice."""
        if not (self._task_tubes_all_stages and np.any(self.rti.tube_rows)):
            return tubes.state_covariance[1:]
        A, B, Hx, Hu, active, varrho = self.last_gain_problem
        remark3 = self._remark3_active          # from `_gains` of this very solution
        if np.array_equal(remark3.input_multiplier, active.input_multiplier):
            return tubes.state_covariance[1:]
        gains = stage_gains(self.tube_gains, self.gain_route,
                            (A, B, Hx, Hu, remark3, varrho), self.riccati)
        return self._tubes(qp, gains, shift).state_covariance[1:]

    def _tube_shift(self, shift_stages: float) -> int:
        """Stages between the solved QP and the next one (`tube_alignment`: 'time'; the
        preparation's shift rounded, 0 for a QP prepared again at the same time as in
        `initialize` and `_converge_tubes`), or 0 ('index', and zoRO)."""
        if self.kind == "zoro" or self.scenario.controller.tube_alignment == "index":
            return 0
        return int(min(max(round(shift_stages), 0), self.N - 1))

    def _tubes(self, qp: PreparedQP, gains: np.ndarray, shift: int = 0) -> Tubes:
        """Tubes of the next QP from the solved QP `qp` and its `gains`. `shift` s > 0
        (`tube_alignment: time`): the next QP's stage i is stage i + s of `qp` in time, so
        its sensitivity starts (Pi_0 = 0) at stage s and is propagated with the A, B, M and
        F~ of stages s, s + 1, ...; the last s stages hold the last stage's, as the shift of
        the guess holds its last stage (RTI.shift). Why: the next QP is linearised along
        those stages, and F~_{k+i|k+i} (31) is the feedback predicted for the time of
        stage i; index alignment (s = 0) propagates the next QP's stage-i tube with the
        dynamics and gains of one stage earlier, F_{k|k} (the gain of the command just
        sent) first. The radii differ by a few per cent (ST-MPC, aperture-low, heavy
        corner: stages 1-5, 0.133 vs 0.136 model units on average), but at the two grid
        points where ST-MPC reached the aperture's wall the time-aligned tubes pass; at
        other corners of P they lose points (docs/results/envelope/s13-aperture-low), so
        'index' stays the default."""
        A, B, M = qp.A, qp.B, qp.M
        if shift:
            A, B, M, gains = (_advance(a, shift) for a in (A, B, M, gains))
        if self._learning_tubes():
            return self._tubes_with_learning(qp, A, B, M, gains)
        # A full W = L L' enters as M L with unit weights (Pi, Theta, Sigma are linear in M).
        M = M if self.param_factor is None else M @ self.param_factor
        if self.kind == "zoro":
            return zoro_tubes(A, B, M, self.zoro_gain, self._tube_weight)
        return self.tube_kernel(A, B, M, gains, self._tube_weight)

    def _learning_tubes(self) -> bool:
        """`estimation.tube_learning: estimator-gain` applies: sensitivity tubes, the filter
        on p alone (its R and Q; the joint filter's samples are noisy), one sample a stage."""
        est = self.estimator
        return (self.scenario.controller.estimation.tube_learning == "estimator-gain"
                and est is not None and self.param_factor is not None
                and self.kind in ("st-mpc", "st-mpc-lqr") and hasattr(est, "inv_noise")
                and self.last_gain_problem is not None
                and abs(self.rti.dt_s - self.period_s) <= 1e-9)

    def _tubes_with_learning(self, qp: PreparedQP, A, B, M, gains) -> Tubes:
        """Theta_i = F~_i Pi_i + G (I - Phi_{i-1}) L (`estimation.tube_learning`): the QP of
        stage i is built i - 1 samples after this one, at an estimate that has learned
        (I - Phi_{i-1}) (p - p_hat) (`learned_fraction`, along the stages' M), and its
        first input follows it by G = du_0/dp_hat of the QP just solved
        (`model_sensitivity` of its gain problem)."""
        est, L = self.estimator, self.param_factor
        u_ref_sensitivity = np.zeros((NU, len(L)))
        u_ref_sensitivity[:, 3] = (hover_input(self.scenario.vehicle, 1.0)
                                   - hover_input(self.scenario.vehicle, 0.0))   # linear in m
        G = model_sensitivity(*self.last_gain_problem, qp.M, u_ref_sensitivity)
        learned = learned_fraction(est.covariance, M, est.inv_noise, est.process_noise)
        offset = np.zeros((self.N, NU, len(L)))
        offset[2:] = G @ learned[1:-1] @ L
        return sensitivity_tubes(A, B, M @ L, gains, np.ones(len(L)), offset)

    def _plan_position_tube(self, tubes: Tubes, shift: int) -> np.ndarray:
        """Pi_r W Pi_r' (N+1, 3, 3) around the solved plan (`Prediction.position_tube`):
        time-aligned tubes describe the next QP's stages, i.e. the plan's stages s.., from
        the known state at stage s (the stages before it: zero)."""
        if not shift:
            return tubes.position_tube
        out = np.zeros_like(tubes.position_tube)
        out[shift:] = tubes.position_tube[:-shift]
        return out

    @property
    def _tube_weight(self) -> np.ndarray:
        return self.param_weight if self.param_factor is None else np.ones(len(self.param_weight))

    # -- online estimation -----------------------------------------------------------------
    def use_estimator(self, estimator: ParameterEstimator | None) -> None:
        """Estimate p in flight: each preparation updates `estimator` with the last two
        (state estimate, command sent) samples, then linearises the next QP at p_hat (and
        its hover feedforward u_h at m_hat) and sizes the tubes by `param_weight()`."""
        self.estimator = estimator
        self.param_factor = None
        self._samples = self._qp_samples = 0       # a new estimator has no samples
        self.estimation_gap()
        if estimator is not None:
            self._apply_estimate()

    def observed(self, measured_s: float, u_sent: np.ndarray, effective_s: float) -> None:
        """What really happened to the last feedback (between it and `prepare`; the
        service's loop): its state estimate was measured at `measured_s` and the command
        `u_sent` went out, in effect on the vehicle from `effective_s` (both on the
        estimates' clock). Without it the estimator takes the feedback's own time and
        command, in effect at once (`flightctl sim`)."""
        self.samples_timed_by_loop = True
        if self._fed is not None:
            self._fed = (self._fed[0], np.array(u_sent, dtype=float), measured_s, effective_s)

    def estimation_gap(self) -> None:
        """A command the controller did not compute went out (the failsafe's), or the
        controller restarts: the estimator pauses (p_hat and its covariance are kept; the
        samples start again at the next feedback)."""
        self._fed = None
        self.timeline.reset()

    def _estimate(self) -> None:
        est = self.estimator
        if est is None or self._fed is None:
            return
        start = time.perf_counter()
        x, u, measured_s, effective_s = self._fed
        # the sample ending at x was taken in the feedback phase (first_sample_feedback)
        sample = None if self._sampled_in_feedback else self.timeline.estimate(x, measured_s)
        self._sampled_in_feedback = False
        self.timeline.command(u, effective_s)
        self._fed = None
        if sample is not None:
            self._update(sample)
        self._apply_estimate()
        self.times.estimation = (time.perf_counter() - start) * 1e3

    def hold_estimate(self) -> None:
        """The estimator takes no more samples: p_hat, its covariance and W stay as they
        are, and every later QP is linearised at that p_hat with tubes from that W. For
        `flightctl.coverage.measure_coverage_estimated`: the tubes of a plan are a promise
        about the deviations of the inputs for p in its W under the feedback of that plan's
        model, which a rollout measures only while the model stays the plan's."""
        self.estimate_held = True

    def _update(self, sample) -> None:
        if self.estimate_held:
            return
        # exactly one period (the sim): the estimator's own step, bit for bit
        interval = (None if abs(sample.interval_s - self.period_s) <= 1e-9
                    else sample.interval_s)
        self.estimator.update(sample.x, sample.u, sample.x_next, interval, sample.u_prev,
                              sample.switch_s)
        self._samples += 1

    def _first_sample_due(self, measured_time_given: bool) -> bool:
        """`estimation.first_sample_feedback`: the QP about to be solved was prepared
        before the estimator had any sample, and the state estimate of this feedback
        completes the first one (the previous feedback's estimate and command are known).
        A loop that reports its samples' times through `observed` (the service) times them
        on the estimates' clock: there the sample is taken here only when the feedback is
        given that time (`measured_s`), else it waits for the preparation as before."""
        return (self.estimator is not None and not self.estimate_held
                and self._samples == 0 and self._qp_samples == 0
                and (measured_time_given or not self.samples_timed_by_loop)
                and self.scenario.controller.estimation.first_sample_feedback != "off"
                and self.timeline.has_estimate
                and (self.kind == "mpc" or self._tube_source is not None))

    def _first_sample_feedback(self, x: np.ndarray, t: float) -> None:
        """The first sample in the feedback phase: update the estimator with it, recompute
        the prepared QP's tubes from the same solution and gains with the new W, and build
        the QP again (its linearisation at the new p_hat with 'model', at the p it was
        prepared at with 'weight'). The preparation of this cycle takes no sample again."""
        start = time.perf_counter()
        sample = self.timeline.estimate(x, t)
        if sample is None:
            return
        self._sampled_in_feedback = True
        self._update(sample)
        p_in = self.rti.linearisation.p_in.copy()
        u_ref = self.rti.cost.u_ref.copy()
        self._apply_estimate()
        if self.scenario.controller.estimation.first_sample_feedback == "weight":
            self.rti.linearisation.p_in[:] = p_in
            self.rti.cost.u_ref[:] = u_ref
        self._qp_samples = self._samples
        changed = {"p_hat": self.rti.linearisation.p_in[0].copy(),
                   "param_weight": self.param_factor @ self.param_factor.T}
        if self._tube_source is not None:
            tubes, capped = self._set_tubes(*self._tube_source)
            self.diagnostics.capped_radii += capped - self.prediction.capped_radii
            changed.update(rho_u=self._rho_u.copy(), capped_radii=capped,
                           position_tube=self._plan_position_tube(tubes,
                                                                  self._tube_source[2]))
        self.prediction = dataclasses.replace(self.prediction, **changed)
        self.rti.prepare(self.rti.prepared.t_s, self._rho_u, self._state_covariance)
        self._prepare_affine()
        self.times.estimation = (time.perf_counter() - start) * 1e3

    def _set_tubes(self, solved_qp: PreparedQP, gains, shift: int = 0):
        """The tubes of `solved_qp` with `gains` and the current W: the next QP's input
        radii (capped) and its task rows' state covariance, `shift` as in `_tubes`.
        Returns (tubes, capped)."""
        tubes = self._tubes(solved_qp, gains, shift)
        self._rho_u, capped = cap_radii(tubes.rho_u, self.rho_cap)
        # stage alignment as for rho_u: the rows on x_{i+1} of the next QP take the tube
        # of x_{i+1} of these tubes
        self._state_covariance = self._task_covariance(solved_qp, tubes, shift)
        return tubes, capped

    def _apply_estimate(self) -> None:
        est = self.estimator
        self.rti.linearisation.p_in[:] = est.p_hat
        self.rti.cost.u_ref[:] = hover_input(self.scenario.vehicle, est.p_hat[3])
        self.param_factor = est.param_factor()

    def _model_params(self) -> tuple[np.ndarray, np.ndarray]:
        """(p of the prediction model (4,), W of the tubes (4, 4))."""
        if self.estimator is None:
            return np.array(self.scenario.vehicle.nominal_params), np.diag(self.param_weight)
        return self.estimator.p_hat.copy(), self.param_factor @ self.param_factor.T

    def _hover_gain(self) -> np.ndarray:
        """F_{0|0} of the MPC regulating hover at the start, no active constraints."""
        x_h = hover_state(self.scenario.start)
        self.rti.reset_guess(x_h)
        qp = self.rti.prepare(0.0)
        gains = riccati_gains(qp.A, qp.B, qp.costs.Hx, qp.costs.Hu, ActiveSet.empty(self.N),
                              self.scenario.controller.prox_regularisation)
        self.rti.prepared = None
        return gains[0]


def _advance(a: np.ndarray, stages: int) -> np.ndarray:
    """a (N, ...) advanced by `stages` along its first axis, the last entry held."""
    return np.concatenate([a[stages:], np.repeat(a[-1:], stages, axis=0)])


def make_controller(kind: str, scenario: Scenario, period_s: float | None = None,
                    **overrides) -> Controller:
    """A controller of `kind` for `scenario`; keyword overrides replace controller settings
    (`horizon=35`, `gains="kkt-lu"`, or dotted names via a dict: `**{"weights.velocity": 0.05}`)."""
    cfg = scenario.controller
    for key, value in overrides.items():
        cfg = replace_path(cfg, key, value)
    if cfg is not scenario.controller:
        scenario = dataclasses.replace(scenario, controller=cfg)
    controller = Controller(kind, scenario, period_s)
    controller.use_estimator(make_estimator(scenario.vehicle, controller.period_s,
                                            cfg.param_deviation_max, cfg.estimation))
    return controller
