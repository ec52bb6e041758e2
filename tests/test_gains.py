"""MPC gains (Sect. III-B, App. A) against finite differences of the QP they come from.

* F_{k|k}: central differences of the solved QP's first input w.r.t. the state estimate
  x_hat, same linearisation, QP tolerance 1e-11, against the UNregularised gains
  (varrho = 1e-9) with the active set read off that solution.
* F~_{k+i|k+i} (31): central differences of the tail QP (stages i..N of the same
  linearisation, built here from the PreparedQP's arrays) w.r.t. x_i.
* Riccati against KKT-LU, with the regularisation of Remark 4 and the Remark 3 active set.

Errors are normalised by the largest gain over the horizon (METHOD.md: F_{k|k} is exactly
zero when all four stage-0 rotors saturate).
"""

from __future__ import annotations

import numpy as np
import pytest

import flightctl
from flightctl.config import QPSettings
from flightctl.envelope import PathRows
from flightctl.gains import (
    ActiveSet,
    DareKernel,
    RiccatiKernel,
    TubeGains,
    kkt_lu_gains,
    own_stage_gains,
    riccati_gains,
    stage_gains,
    tangent_basis,
    tube_gain_problem,
)
from flightctl.model import NU, NX, hover_state
from flightctl.ocp import StageCosts
from flightctl.qp import ProxQPSolver, condense
from sitl.plant import Plant

TIGHT = {"qp.eps_abs": 1e-11, "qp.max_iter": 10000}
ACTIVE_TOL = 1e-7      # |mu| above this: active
H_FD = 1e-6            # finite-difference step on x_hat / x_i (<= 1e-5, METHOD.md)
UNREG = 1e-12          # "unregularised" varrho (1e-9 leaves 4e-6 at the pinned-z stages)
FD_RTOL = 1e-6         # FD error / max gain over the horizon


def fly_until(scenario_name: str, kind: str, stop, max_cycles: int = 200, **overrides):
    """Closed loop with the nominal plant; returns (controller, x_hat, k) at the first cycle
    where stop(k, controller) holds, right after the feedback phase: controller.rti.prepared
    is then the QP just solved and controller._solution its solution."""
    sc = flightctl.load_scenario(scenario_name)
    # The Remark 3 gain problem of every stage (the paper's); own-stage has its own tests.
    # The paper's Alg. 1 start too (L1-L4, no initial tube iterations): the cases below
    # are cycles of that flight (its stage 18 of the aperture case has an FD error of
    # 1.0e-6 of the largest gain after the iterations, at the tolerance)
    c = flightctl.make_controller(kind, sc, **{"remark3": "all-stages",
                                               "initial_tube_iterations": 0, **overrides})
    x = hover_state(sc.start)
    plant = Plant(sc.vehicle, c.period_s, x, aperture=sc.aperture)
    c.initialize(x, 0.0)
    for k in range(max_cycles):
        u = c.feedback(x, k * c.period_s)
        assert c._solution[0].status.ok, (k, c._solution[0].status)
        if stop(k, c):
            return c, x, k
        c.prepare()
        x = plant.step(u).x
    raise AssertionError(f"stop condition never met in {max_cycles} cycles")


def all_active(sol, qp) -> ActiveSet:
    """Every active inequality of the solution (tightened or not): what the QP itself sees."""
    mu_u = np.abs(sol.box_multipliers)
    mu_x = np.abs(sol.row_multipliers).reshape(qp.rows.gradient.shape[:2])
    return ActiveSet(np.where(mu_u > ACTIVE_TOL, mu_u, 0.0),
                     np.where(mu_x > ACTIVE_TOL, mu_x, 0.0), qp.rows.gradient)


def active_pattern(sol):
    box = np.sign(sol.box_multipliers) * (np.abs(sol.box_multipliers) > ACTIVE_TOL)
    rows = np.sign(sol.row_multipliers) * (np.abs(sol.row_multipliers) > ACTIVE_TOL)
    return np.concatenate([box.ravel(), rows.ravel()])


def assert_strictly_complementary(sol, lo, hi, row_val=None, row_lo=None, row_hi=None):
    """No weakly active constraint (at the bound with ~zero multiplier): the solution map is
    differentiable there and the central differences mean something."""
    slack = np.minimum(sol.du - lo, hi - sol.du).reshape(-1, NU)
    mu = np.abs(sol.box_multipliers)
    assert np.all((mu > 1e-5) | (slack > 1e-6)), "weakly active input bound"
    assert np.all((mu < ACTIVE_TOL) | (slack < 1e-8)), "multiplier on a slack bound"
    if row_val is not None and len(row_val):
        slack = np.minimum(row_val - row_lo, row_hi - row_val)
        mu = np.abs(sol.row_multipliers)
        assert np.all((mu > 1e-5) | (slack > 1e-6)), "weakly active aperture row"


def central_difference(solve, x0: np.ndarray, base_pattern, n_out: int, h: float = H_FD):
    """d(first n_out entries of du)/dx0 by central differences; checks that the active set
    is the same at the +/- perturbations as at x0."""
    J = np.zeros((n_out, NX))
    for j in range(NX):
        e = np.zeros(NX)
        e[j] = h
        plus, minus = solve(x0 + e), solve(x0 - e)
        for s in (plus, minus):
            assert s.status.ok
            np.testing.assert_array_equal(active_pattern(s), base_pattern,
                                          err_msg=f"active set changes along x[{j}]")
        J[:, j] = (plus.du[:n_out] - minus.du[:n_out]) / (2 * h)
    return J


def gain_problem(qp, active):
    return qp.A, qp.B, qp.costs.Hx, qp.costs.Hu, active


# -- cycles used below ---------------------------------------------------------------------

def hover_cycle():
    """track-A at t = 1.0 s: the start-up saturation (first ~0.25 s) is over, the drone
    cruises the first segment near hover input, no inequality is active."""
    return fly_until("track-A", "st-mpc", lambda k, c: k == 50, **TIGHT)


def aperture_cycle():
    """aperture: the first cycle where the prediction crosses the footprint with the row
    multiplier nonzero and at least two stage-0 rotors free (so F_{k|k} is not zero). The
    paper's rows (over the footprint only): with the `aperture` controller's look-ahead that
    cycle is k = 2, its only active row at stage 23, where the F P^-1 route's P is singular
    in z (2.3 off the finite differences; the Riccati route 1.7e-7)."""
    def stop(k, c):
        sol = c._solution[0]
        free0 = np.sum(np.abs(sol.box_multipliers[0]) <= ACTIVE_TOL)
        rows = c.rti.prepared.rows
        mu = np.abs(sol.row_multipliers).reshape(rows.gradient.shape[:2])
        return np.any(mu[:, rows.labels.index("aperture")] > 1e-6) and free0 >= 2
    # the cycle measured above, with index-aligned tubes (the default); with the opt-in
    # time-aligned ones the first such cycle has other tubes, and the F P^-1 route (not
    # the Riccati route, which flies) is off the differences by 3.5e-6 at stage 18 there
    return fly_until("aperture", "st-mpc", stop, **TIGHT, aperture_lookahead_s=0.0,
                     tube_alignment="index")


def saturated_cycle():
    """track-A right after the start: stage-0 rotors saturated, Remark 3 drops the bounds
    that only the tightening makes active."""
    def stop(k, c):
        sol = c._solution[0]
        return k >= 1 and np.any(np.abs(sol.box_multipliers[0]) > ACTIVE_TOL)
    return fly_until("track-A", "st-mpc", stop)


# -- 1. F_{k|k} against finite differences of the QP in x_hat --------------------------------

@pytest.mark.parametrize("cycle", [hover_cycle, aperture_cycle], ids=["free", "aperture"])
def test_first_gain_matches_finite_differences_of_the_qp(cycle):
    c, x_hat, k = cycle()
    qp = c.rti.prepared
    # differences of the hard QP (the soft one equals it here, tests/test_envelope.py, but
    # its slacks' penalty costs digits at this tolerance)
    c.rti.solver = ProxQPSolver(c.N, len(qp.condensed.C), QPSettings(eps_abs=1e-11,
                                                                      max_iter=10000))
    c.rti.solver.load(qp.condensed)
    base = c.rti.feedback(x_hat)[0]
    np.testing.assert_allclose(base.du, c._solution[0].du, atol=1e-7)
    cq = qp.condensed
    row_val = cq.C @ base.du + cq.C_x0 @ (x_hat - qp.x_bar[0]) if len(cq.C) else None
    assert_strictly_complementary(base, cq.box_lower, cq.box_upper, row_val,
                                  cq.row_lower, cq.row_upper)
    pattern = active_pattern(base)
    if cycle is hover_cycle:
        assert not np.any(pattern), "expected no active inequality"
    else:
        assert np.any(np.abs(base.row_multipliers) > 1e-6), "expected the aperture row active"

    fd = central_difference(lambda x: c.rti.feedback(x)[0], x_hat, pattern, NU)
    active = all_active(base, qp)
    kkt = kkt_lu_gains(*gain_problem(qp, active), UNREG)
    ric = riccati_gains(*gain_problem(qp, active), UNREG)
    scale = np.abs(kkt.input_sensitivity).max()
    assert scale > 1e-3
    err_kkt = np.abs(fd - kkt.gains[0]).max() / scale
    err_ric = np.abs(fd - ric[0]).max() / scale
    print(f"\nk={k} max|F| over horizon {scale:.3g}, max|F_k|k| {np.abs(fd).max():.3g}, "
          f"FD err kkt {err_kkt:.2e}, riccati {err_ric:.2e}")
    assert np.abs(fd).max() > 1e-2 * scale, "F_{k|k} is (nearly) zero: not a useful check"
    assert err_kkt < FD_RTOL
    assert err_ric < FD_RTOL
    # the whole dy/dx_hat block of the inputs, not only stage 0
    fd_all = central_difference(lambda x: c.rti.feedback(x)[0], x_hat, pattern, c.N * NU)
    F_all = kkt.input_sensitivity.reshape(c.N * NU, NX)
    assert np.abs(fd_all - F_all).max() / scale < FD_RTOL


# -- 2. F~_{k+i|k+i} against finite differences of the tail QP in x_i -------------------------

def tail_solver(qp, i: int):
    """The QP of stages i..N of the same linearisation, as a function of dx_i."""
    cq = qp.condensed
    N = qp.A.shape[0]
    costs = StageCosts(qp.costs.Hx[i:], qp.costs.gx[i:], qp.costs.Hu[i:], qp.costs.gu[i:])
    r = qp.rows
    rows = PathRows(r.gradient[i:], r.lower[i:], r.upper[i:], r.rho[i:], r.labels)
    tail = condense(qp.A[i:], qp.B[i:], cq.defects[i:], costs, cq.box_lower[NU * i:],
                    cq.box_upper[NU * i:], rows, qp.x_bar[i + 1:])
    solver = ProxQPSolver(N - i, (N - i) * r.n_rows, QPSettings(eps_abs=1e-11, max_iter=10000))
    solver.load(tail)
    return solver.solve


@pytest.mark.parametrize("cycle", [hover_cycle, aperture_cycle], ids=["free", "aperture"])
def test_future_gains_match_finite_differences_of_the_tail_qp(cycle):
    c, x_hat, k = cycle()
    qp = c.rti.prepared
    sol, x_pred, _ = c.rti.feedback(x_hat)
    active = all_active(sol, qp)
    kkt = kkt_lu_gains(*gain_problem(qp, active), UNREG)
    ric = riccati_gains(*gain_problem(qp, active), UNREG)
    scale = np.abs(ric).max()   # the deadbeat gains before the aperture row dominate
    checked = 0
    for i in (1, 3, 8, 12, 18, c.N - 2):
        solve = tail_solver(qp, i)
        dx_i = x_pred[i] - qp.x_bar[i]
        base = solve(dx_i)
        assert base.status.ok
        # principle of optimality: the tail QP at the predicted x_i is the tail of the plan
        np.testing.assert_allclose(base.du, sol.du[NU * i:], atol=1e-7)
        pattern = active_pattern(base)
        np.testing.assert_array_equal(pattern[:NU * (c.N - i)],
                                      active_pattern(sol)[NU * i:NU * c.N])
        try:
            fd = central_difference(solve, dx_i, pattern, NU)
        except AssertionError:
            continue   # active set not locally constant at this stage: no derivative
        err_ric = np.abs(fd - ric[i]).max() / scale
        err_kkt = np.abs(fd - kkt.gains[i]).max() / scale
        print(f"\nk={k} stage {i}: max|dU_i/dx_i| {np.abs(fd).max():.3g} "
              f"(max gain {scale:.3g}), "
              f"err riccati {err_ric:.2e}, err F P^-1 {err_kkt:.2e}")
        assert err_ric < FD_RTOL, i
        assert err_kkt < FD_RTOL, i
        checked += 1
    assert checked >= 4


# -- 3. Riccati == KKT-LU ------------------------------------------------------------------

@pytest.mark.parametrize("cycle", [hover_cycle, saturated_cycle, aperture_cycle],
                         ids=["free", "saturated", "aperture"])
@pytest.mark.parametrize("varrho", [1e-2, 1e-6])
def test_riccati_equals_kkt_lu(cycle, varrho):
    c, x_hat, k = cycle()
    qp = c.rti.prepared
    sol = c._solution[0]
    remark3 = c.active_set(qp, sol)
    if cycle is saturated_cycle:
        assert np.any(remark3.input_multiplier[0] > 0), "expected saturated stage-0 inputs"
    if cycle is aperture_cycle:
        assert np.any(remark3.state_multiplier > 0), "expected the aperture row kept"
    kernels = (RiccatiKernel(c.N), c.riccati)   # dense, and the controller's (A's pattern)
    assert c.riccati.call is not kernels[0].call
    for active in (remark3, ActiveSet.empty(c.N), all_active(sol, qp)):
        kkt = kkt_lu_gains(*gain_problem(qp, active), varrho)
        ric = riccati_gains(*gain_problem(qp, active), varrho)
        scale = np.abs(kkt.gains).max()
        err = np.abs(ric - kkt.gains).max() / scale
        assert err < 1e-6, (k, varrho, err)
        for kernel in kernels:
            compiled = np.array(kernel(*gain_problem(qp, active), varrho))
            err = np.abs(compiled - kkt.gains).max() / scale
            assert err < 1e-6, (k, varrho, "compiled Riccati", err)
        # F~_0 is F_{k|k} by definition
        np.testing.assert_array_equal(kkt.gains[0], kkt.input_sensitivity[0])


@pytest.mark.parametrize("setting", list(TubeGains), ids=[s.value for s in TubeGains])
def test_controller_gains_are_those_of_its_active_set(setting):
    """The controller's own gains (Riccati route, varrho of the config) equal KKT-LU on the
    Remark 3 active set of the QP it solved, for each tube_gains setting; its gain problem
    is that QP's, with only the terminal Hessian replaced for infinite-tail (by a DARE
    solution of the last stage within 2 % of a cold one, which warm starts track)."""
    def stop(k, c):
        sol = c._solution[0]
        return k >= 1 and np.any(np.abs(sol.box_multipliers[0]) > ACTIVE_TOL)
    c, x_hat, k = fly_until("track-A", "st-mpc", stop, tube_gains=setting.value)
    qp, sol = c.rti.prepared, c._solution[0]
    active = c.active_set(qp, sol)
    c.prepare()
    varrho = c.scenario.controller.prox_regularisation
    A, B, Hx, Hu, used_active, used_varrho = c.last_gain_problem
    np.testing.assert_array_equal(Hx[:-1], qp.costs.Hx[:-1])
    np.testing.assert_array_equal(used_active.input_multiplier, active.input_multiplier)
    assert used_varrho == varrho and A is qp.A and Hu is qp.costs.Hu
    if setting is TubeGains.INFINITE_TAIL:
        N = c.N
        cold = DareKernel()(A[-1], B[-1], Hx[N - 1], Hu[-1], qp.x_bar[N - 1])
        assert np.abs(Hx[N] - cold).max() / np.abs(cold).max() < 2e-2
    else:
        np.testing.assert_array_equal(Hx[-1], qp.costs.Hx[-1])
    kkt = stage_gains(setting, "kkt-lu", (qp.A, qp.B, Hx, qp.costs.Hu, active, varrho))
    err = np.abs(c.prediction.gains - kkt).max() / np.abs(kkt).max()
    assert err < 1e-6


# -- 4. tube_gains settings: the same gains by both routes ---------------------------------

@pytest.mark.parametrize("cycle", [hover_cycle, saturated_cycle, aperture_cycle],
                         ids=["free", "saturated", "aperture"])
@pytest.mark.parametrize("setting", list(TubeGains), ids=[s.value for s in TubeGains])
def test_tube_gain_settings_agree_across_routes(cycle, setting):
    c, x_hat, k = cycle()
    qp, sol = c.rti.prepared, c._solution[0]
    varrho = c.scenario.controller.prox_regularisation
    problem = tube_gain_problem(setting, qp.A, qp.B, qp.costs.Hx, qp.costs.Hu,
                                c.active_set(qp, sol), varrho, qp.x_bar, DareKernel())
    kkt = stage_gains(setting, "kkt-lu", problem)
    ric = stage_gains(setting, "riccati", problem)
    scale = np.abs(kkt).max()
    assert np.abs(ric - kkt).max() / scale < 1e-6, (setting, k)
    for kernel in compiled_kernels(c):
        compiled = stage_gains(setting, "riccati", problem, kernel)
        assert np.abs(compiled - kkt).max() / scale < 1e-6, (setting, k, kernel.receding)
    paper = stage_gains(TubeGains.PAPER, "kkt-lu", problem)
    # stage 0 is F_{k|k} of the gain problem in every setting
    np.testing.assert_allclose(kkt[0], paper[0], rtol=0, atol=1e-9 * scale)
    if setting is TubeGains.PAPER:
        np.testing.assert_array_equal(problem[2], qp.costs.Hx)


@pytest.mark.parametrize("setting", list(TubeGains), ids=[s.value for s in TubeGains])
def test_remark3_own_stage_agrees_across_routes(setting):
    """remark3: own-stage. KKT-LU (one tail KKT per stage: stage i with its Remark 3 set,
    the later stages with every active bound) against the Riccati routes (numpy, and the
    compiled kernels), on a cycle where bounds active only because of the tightening exist
    at later stages. The controller flies these gains. Where no such bound exists, the
    gains are the paper's Remark 3 gains."""
    c, x_hat, k = fly_until("track-B", "st-mpc", _tightened_only_at_later_stages,
                            remark3="own-stage", tube_gains=setting.value)
    qp, sol = c.rti.prepared, c._solution[0]
    varrho = c.scenario.controller.prox_regularisation
    own = c.active_set(qp, sol)
    problem = tube_gain_problem(setting, qp.A, qp.B, qp.costs.Hx, qp.costs.Hu,
                                c.active_set(qp, sol, tightened_too=True), varrho, qp.x_bar,
                                DareKernel())
    kkt = own_stage_gains(setting, "kkt-lu", problem, own)
    scale = np.abs(kkt).max()
    ric = own_stage_gains(setting, "riccati", problem, own)
    assert np.abs(ric - kkt).max() / scale < 1e-6, (setting, k)
    for kernel in compiled_kernels(c, own_stage=(False, True)):
        compiled = own_stage_gains(setting, "riccati", problem, own, kernel)
        assert np.abs(compiled - kkt).max() / scale < 1e-6, (setting, k, kernel.receding,
                                                             kernel.own_stage)
    r3 = stage_gains(setting, "kkt-lu", problem[:4] + (own, varrho))
    assert np.abs(kkt - r3).max() / scale > 1e-3    # the later stages' bounds matter
    # with no tightened-only bound anywhere, own-stage is the paper's Remark 3
    same = own_stage_gains(setting, "kkt-lu", problem[:4] + (own, varrho), own)
    assert np.abs(same - r3).max() / scale < 1e-6
    c.prepare()     # the controller's own gains of that QP (its tube_gains, own-stage)
    A, B, Hx, Hu, used, _ = c.last_gain_problem
    flown = own_stage_gains(setting, "kkt-lu", (A, B, Hx, Hu, used, varrho), own)
    assert np.abs(c.prediction.gains - flown).max() / scale < 1e-6


def compiled_kernels(c, own_stage=(False,)):
    """Every compiled Riccati variant: dense, and with the controller's pattern of A (what
    flies), each plain and receding (and own-stage if asked)."""
    pattern = c.rti.linearisation.state_pattern
    return [RiccatiKernel(c.N, receding=r, state_pattern=p, own_stage=o)
            for r in (False, True) for p in (None, pattern) for o in own_stage]


def _tightened_only_at_later_stages(k, c) -> bool:
    sol = c._solution[0]
    qp = c.rti.prepared
    tight_only = (np.abs(sol.box_multipliers) > ACTIVE_TOL) & (qp.rho_u > 0)
    return k >= 5 and bool(np.any(tight_only[1:]))


def test_cost_to_go_from_the_multipliers_equals_riccati():
    """KKT-LU's P_1 = -(d lambda_1 / d x_hat) P_{k+1|k}^-1 is the Riccati P_1."""
    for cycle in (hover_cycle, aperture_cycle):
        c, x_hat, k = cycle()
        qp, sol = c.rti.prepared, c._solution[0]
        problem = (*gain_problem(qp, c.active_set(qp, sol)), 1e-2)
        _, P_1 = riccati_gains(*problem, with_cost_to_go=True)
        kkt = kkt_lu_gains(*problem)
        assert np.abs(kkt.cost_to_go_1 - P_1).max() / np.abs(P_1).max() < 1e-6
        kernel = RiccatiKernel(c.N)
        kernel(*problem)
        assert np.abs(kernel.cost_to_go_1 - P_1).max() / np.abs(P_1).max() < 1e-9


def test_infinite_tail_is_the_lqr_of_the_last_stage():
    """The DARE solution against scipy's (a different algorithm), and the last stage's
    gain against the infinite-horizon LQR gain built from scipy's solution."""
    import scipy.linalg as sl

    c, x_hat, k = hover_cycle()
    qp = c.rti.prepared
    N = c.N
    A, B, Q, R = qp.A[-1], qp.B[-1], qp.costs.Hx[N - 1], qp.costs.Hu[-1]
    T = tangent_basis(qp.x_bar[N - 1])
    np.testing.assert_allclose(T.T @ T, np.eye(NX - 1), atol=1e-12)
    assert np.abs(T.T @ np.r_[np.zeros(6), qp.x_bar[N - 1, 6:10], np.zeros(3)]).max() < 1e-12
    X = T @ sl.solve_discrete_are(T.T @ A @ T, T.T @ B, T.T @ Q @ T, R) @ T.T
    # dense, and with A's pattern (the controller's kernel)
    for dare in (DareKernel(), DareKernel(state_pattern=c.rti.linearisation.state_pattern)):
        P = dare(A, B, Q, R, qp.x_bar[N - 1], terminal=qp.costs.Hx[N])
        assert dare.last_change < 1e-6
        assert np.abs(P - X).max() / np.abs(X).max() < 1e-5
    lqr = -np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    problem = tube_gain_problem(TubeGains.INFINITE_TAIL, qp.A, qp.B, qp.costs.Hx,
                                qp.costs.Hu, ActiveSet.empty(N), 1e-2, qp.x_bar, DareKernel())
    gains = stage_gains(TubeGains.INFINITE_TAIL, "kkt-lu", problem)
    assert np.abs(gains[-1] - lqr).max() / np.abs(lqr).max() < 1e-5
    paper = stage_gains(TubeGains.PAPER, "kkt-lu", problem[:2] + (qp.costs.Hx,)
                        + problem[3:])
    assert np.abs(paper[-1]).max() < 0.5 * np.abs(lqr).max(), "the paper's tail is weak"


def test_warm_started_dare_tracks_the_cold_solution_in_flight():
    """In flight the DARE runs one chunk per cycle from the previous solution: after 2 s
    of track-B its terminal cost is within 2 % of a cold solve at that cycle."""
    c, x_hat, k = fly_until("track-B", "st-mpc", lambda k, c: k == 100,
                            tube_gains="infinite-tail")
    c.prepare()   # the gains of the QP solved at k, with the warm DARE
    A, B, Hx, Hu, _, _ = c.last_gain_problem
    N = c.N
    qp_x_bar = c.prediction.x
    cold = DareKernel()(A[-1], B[-1], Hx[N - 1], Hu[-1], qp_x_bar[N - 1], terminal=None)
    assert np.abs(Hx[N] - cold).max() / np.abs(cold).max() < 2e-2


def test_dare_falls_back_to_the_terminal_hessian_on_a_non_finite_stage():
    """A NaN in the stage data never leaves the DARE as a gain problem: that cycle uses the
    OCP's terminal Hessian and the next call starts cold."""
    c, x_hat, k = hover_cycle()
    qp = c.rti.prepared
    N = c.N
    dare = DareKernel()
    args = (qp.A[-1], qp.B[-1], qp.costs.Hx[N - 1], qp.costs.Hu[-1], qp.x_bar[N - 1])
    good = dare(*args, terminal=qp.costs.Hx[N])
    A_bad = qp.A[-1].copy()
    A_bad[0, 0] = np.nan
    out = dare(A_bad, *args[1:], terminal=qp.costs.Hx[N])
    np.testing.assert_array_equal(out, qp.costs.Hx[N])
    assert dare.failures == 1 and not dare.warm
    np.testing.assert_allclose(dare(*args, terminal=qp.costs.Hx[N]), good, rtol=1e-9)


def test_the_pattern_of_a_holds_every_nonzero_of_the_linearisation():
    """The kernels skip A's entries outside `state_pattern`: in flight (a saturated
    start, the aperture) they are exactly zero, and the pattern does leave work out."""
    for cycle in (saturated_cycle, aperture_cycle):
        c, _, _ = cycle()
        pattern = c.rti.linearisation.state_pattern
        assert np.all(c.rti.prepared.A[:, ~pattern] == 0.0)
        assert 0.4 * NX * NX < np.count_nonzero(pattern) < 0.7 * NX * NX


def test_compiled_riccati_at_a_horizon_casadi_names_otherwise():
    """N = 10: CasADi names that accumulation after its step ('s_acc10'), which crashed the
    compiled kernel's look-up; it must equal KKT-LU there as at any other horizon."""
    c, _, _ = fly_until("track-A", "st-mpc", lambda k, c: k >= 5, horizon=10)
    qp, active = c.rti.prepared, ActiveSet.empty(c.N)
    kkt = kkt_lu_gains(*gain_problem(qp, active), 1e-2)
    compiled = np.array(RiccatiKernel(c.N)(*gain_problem(qp, active), 1e-2))
    assert np.abs(compiled - kkt.gains).max() / np.abs(kkt.gains).max() < 1e-6
