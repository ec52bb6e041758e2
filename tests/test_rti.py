"""RTI against the same OCP solved as an NLP by IPOPT, and the controller's failure handling."""

import dataclasses
from types import SimpleNamespace

import casadi as ca
import numpy as np
import proxsuite
import pytest
from test_envelope import _hard_by_quadprog

from flightctl import make_controller
from flightctl.config import replace_path
from flightctl.model import continuous_dynamics, hover_state, rk4
from flightctl.qp import (
    HARD_FIRST_MAX_ITER,
    SolveStatus,
    infeasibility_margin,
    pair_certificate,
)
from flightctl.rti import RTI, align_quaternion
from flightctl.scenario import load_scenario
from sitl.plant import Plant

PROXQP = proxsuite.proxqp.QPSolverOutput


def _tight(scenario):
    cfg = replace_path(scenario.controller, "qp.eps_abs", 1e-11)
    return scenario.with_controller(replace_path(cfg, "qp.max_iter", 5000))


def _quat_mul(a, b):
    """Hamilton product (w, x, y, z)."""
    return ca.vertcat(a[0] * b[0] - ca.dot(a[1:4], b[1:4]),
                      a[0] * b[1:4] + b[0] * a[1:4] + ca.cross(a[1:4], b[1:4]))


def _ipopt_ocp(scenario, x_hat, t0, band=None):
    """The OCP (20) with cost (35)/(36) as a multiple-shooting NLP, solved by IPOPT from the
    trivial guess (hold x_hat, hover input), with the scenario's envelope as exact nonlinear
    constraints on x_1..x_N. `band` = (stage mask (N,), z_lo, z_hi) imposes
    z_lo <= z_{i+1} <= z_hi on the masked stages i."""
    v, c = scenario.vehicle, scenario.controller
    N, dt = c.horizon, c.dt_s
    F = rk4(continuous_dynamics(v), dt, 1)
    p_c = np.array(v.nominal_params)
    pos, vel, quat = scenario.reference(t0 + dt * np.arange(N + 1))
    w = c.weights
    Q = np.diag([*w.position, *w.velocity, *w.attitude, *w.angular_rate])
    R = np.diag(w.input)
    u_h = v.hover_input
    X, U = ca.SX.sym("X", 13, N + 1), ca.SX.sym("U", 4, N)
    cost = 0
    g, lbg, ubg = [X[:, 0] - x_hat], [0.0] * 13, [0.0] * 13
    for i in range(N + 1):
        q_d_inv = np.array([quat[i, 0], *(-quat[i, 1:])])
        e = ca.vertcat(X[0:3, i] - pos[i], X[3:6, i] - vel[i],
                       _quat_mul(X[6:10, i], q_d_inv)[1:4], X[10:13, i])
        factor = c.terminal_weight_factor if i == N else 1.0
        cost += factor * ca.mtimes([e.T, Q, e])
        if i == N:
            break
        du = U[:, i] - u_h
        cost += ca.mtimes([du.T, R, du])
        g.append(X[:, i + 1] - F(X[:, i], U[:, i], p_c))
        lbg += [0.0] * 13
        ubg += [0.0] * 13
        # the envelope (flightctl.envelope), exact: floor, tilt, horizontal/vertical speed
        env, xn = scenario.envelope, X[:, i + 1]
        g += [xn[2], 2 * (xn[7] ** 2 + xn[8] ** 2), xn[3] ** 2 + xn[4] ** 2, xn[5]]
        lbg += [env.floor_z_m + env.floor_margin_m, -np.inf, -np.inf,
                -env.max_speed_vertical_m_s]
        ubg += [np.inf, 1 - np.cos(np.radians(env.max_tilt_deg)),
                env.max_speed_horizontal_m_s ** 2, env.max_speed_vertical_m_s]
        if band is not None and band[0][i]:
            g.append(X[2, i + 1])
            lbg.append(band[1])
            ubg.append(band[2])
    z = ca.vertcat(ca.vec(X), ca.vec(U))
    n_x = 13 * (N + 1)
    lbz = np.r_[np.full(n_x, -np.inf), np.full(4 * N, v.input_min)]
    ubz = np.r_[np.full(n_x, np.inf), np.full(4 * N, v.input_max)]
    z0 = np.r_[np.tile(x_hat, N + 1), np.full(4 * N, u_h)]
    solver = ca.nlpsol("ocp", "ipopt", {"x": z, "f": cost, "g": ca.vertcat(*g)},
                       {"ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12,
                        "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False})
    res = solver(x0=z0, lbx=lbz, ubx=ubz, lbg=np.array(lbg), ubg=np.array(ubg))
    assert solver.stats()["success"], solver.stats()["return_status"]
    zs = np.array(res["x"]).ravel()
    # casadi vec() is column-major: column i of X is the state of stage i.
    return zs[:n_x].reshape(N + 1, 13), zs[n_x:].reshape(N, 4)


def test_rti_converged_equals_ipopt_tracking():
    sc = _tight(load_scenario("track-A"))
    v = sc.vehicle
    x_hat = hover_state(sc.start)
    t0 = 1.0  # the reference is 1 m ahead: the inputs are pushed onto their bounds
    rti = RTI(sc)
    rti.reset_guess(x_hat)
    sol, x, u = rti.solve_to_convergence(x_hat, t0, tol=1e-10)
    assert sol.status is SolveStatus.SOLVED
    X, U = _ipopt_ocp(sc, x_hat, t0)
    # The constraints are really exercised, on both sides.
    assert np.sum(U > v.input_max - 1e-7) >= 4 and np.sum(U < v.input_min + 1e-7) >= 1
    np.testing.assert_allclose(u, U, atol=1e-5)
    np.testing.assert_allclose(x, X, atol=1e-5)
    # ProxQP's sign convention: upper bound active <=> positive multiplier.
    mu = sol.box_multipliers
    assert np.all(mu[U > v.input_max - 1e-7] > 0) and np.all(mu[U < v.input_min + 1e-7] < 0)


def test_rti_converged_equals_ipopt_heading_reference():
    # Yaw following the path, with the horizon crossing a corner where q_d turns by 90 deg:
    # exercises the attitude residual (q q_d^-1)_v with q_d != identity.
    sc = _tight(load_scenario("track-A-yaw"))
    t0 = 2.0
    pos, _, quat = sc.reference(t0 + sc.controller.dt_s * np.arange(sc.controller.horizon + 1))
    assert abs(quat[0, 3]) < 1e-9 and quat[-1, 3] > 0.5
    x_hat = hover_state(pos[0])
    rti = RTI(sc)
    rti.reset_guess(x_hat)
    sol, x, u = rti.solve_to_convergence(x_hat, t0, tol=1e-10)
    assert sol.status is SolveStatus.SOLVED
    X, U = _ipopt_ocp(sc, x_hat, t0)
    assert np.abs(X[-1, 9]) > 1e-3  # the prediction does yaw
    np.testing.assert_allclose(u, U, atol=1e-5)
    np.testing.assert_allclose(x, X, atol=1e-5)


# The aperture geometry of this test, fixed here so that edits of the shipped scenario do not
# move the state below away from the gap.
APERTURE_SCENARIO = """
kind: aperture
vehicle: iris_sim
controller: aperture
start: [0.0, 0.0, 1.0]
goal: [3.0, 0.0, 1.0]
aperture: {x_range: [1.4, 1.6], y_range: [-1.0, 1.0], center_z: 0.6, half_height: 0.1}
duration_s: 3.0
"""


def test_rti_converged_equals_ipopt_through_the_aperture(tmp_path):
    path = tmp_path / "gap.yaml"
    path.write_text(APERTURE_SCENARIO)
    # the NLP below is the paper's (38): rows over the footprint only
    sc = _paper_rows(_tight(load_scenario(path)))
    ap = sc.aperture
    x_hat = hover_state([1.0, 0.0, 0.62])
    x_hat[3] = 1.5  # flying towards the gap
    rti = RTI(sc)
    rti.reset_guess(x_hat)
    sol, x, u = rti.solve_to_convergence(x_hat, 0.0, tol=1e-10)
    assert sol.status is SolveStatus.SOLVED
    # The footprint membership of the converged prediction, decided here, not by the code.
    xy = x[1:, :2]
    mask = ((xy[:, 0] >= ap.x_range[0]) & (xy[:, 0] <= ap.x_range[1])
            & (xy[:, 1] >= ap.y_range[0]) & (xy[:, 1] <= ap.y_range[1]))
    assert 2 <= mask.sum() < len(mask)
    # No stage sits on a footprint edge, so the mask is unambiguous.
    assert np.min(np.abs(xy[:, 0, None] - np.array(ap.x_range)[None, :])) > 5e-3
    rows = rti.prepared.rows
    r_ap = rows.labels.index("aperture")
    np.testing.assert_array_equal(rows.upper[:, r_ap] < 1e19, mask)
    lo, hi = ap.center_z - ap.half_height, ap.center_z + ap.half_height
    X, U = _ipopt_ocp(sc, x_hat, 0.0, band=(mask, lo, hi))
    z_band = X[1:, 2][mask]
    assert np.all(z_band <= hi + 1e-8) and np.all(z_band >= lo - 1e-8)
    assert np.any(np.abs(z_band - hi) < 1e-7)  # the band is active
    assert np.any(x[1:, 2] > hi + 1e-3)  # ... and binding: outside the footprint it climbs
    np.testing.assert_allclose(u, U, atol=1e-5)
    np.testing.assert_allclose(x, X, atol=1e-5)
    active = np.abs(X[1:, 2] - hi) < 1e-7
    assert np.all(sol.row_multipliers.reshape(len(mask), -1)[:, r_ap][active & mask] > 0)


# -- failure handling -------------------------------------------------------------------------


class _FaultyQP:
    """Wraps the real ProxQP object; its results report `status` and, optionally, NaN."""

    def __init__(self, real, status, nan):
        self.real, self.status, self.nan = real, status, nan

    @property
    def settings(self):
        return self.real.settings

    def update(self, **kwargs):
        self.real.update(**kwargs)

    def init(self, **kwargs):      # the soft QP's first load (no earlier cycle needed it)
        self.real.init(**kwargs)

    def solve(self, *args):
        self.real.solve(*args)

    @property
    def results(self):
        res = self.real.results
        x = np.array(res.x)
        if self.nan:
            x[:] = np.nan
        return SimpleNamespace(x=x, z=np.array(res.z),
                               info=SimpleNamespace(status=self.status, iter=res.info.iter,
                                                    iter_ext=res.info.iter_ext))


def _fly_a_little(cycles=10):
    sc = load_scenario("track-A")
    c = make_controller("mpc", sc)
    plant = Plant(sc.vehicle, c.period_s, hover_state(sc.start))
    t = 0.0
    for _ in range(cycles):
        plant.step(c.step(plant.x, t))
        t += c.period_s
        assert c.prediction.status is SolveStatus.SOLVED
    return sc, c, plant, t


def _check_fallback(c, u_cmd, u_expected):
    assert np.all(np.isfinite(u_cmd))
    assert np.all(u_cmd >= c.rti.u_min) and np.all(u_cmd <= c.rti.u_max)
    np.testing.assert_allclose(u_cmd, np.clip(u_expected, c.rti.u_min, c.rti.u_max),
                               atol=1e-12)


@pytest.mark.parametrize("inject, expected", [
    ("max_iter", SolveStatus.MAX_ITER),
    (PROXQP.PROXQP_MAX_ITER_REACHED, SolveStatus.MAX_ITER),
    (PROXQP.PROXQP_PRIMAL_INFEASIBLE, SolveStatus.PRIMAL_INFEASIBLE),
    ("nan", SolveStatus.NON_FINITE),
])
def test_solver_failure_falls_back_to_shifted_solution(inject, expected):
    _, c, plant, t = _fly_a_little()
    # the fault in the soft QP's solver; the hard-first attempt (qp.py) fails before it
    real = c.rti.solver.qp
    c.rti.solver.hard.qp.settings.max_iter = 1
    u_prev = c.prediction.u.copy()  # the last solution; the next guess is it shifted by one
    if inject == "max_iter":
        real.settings.max_iter = 1  # a real ProxQP failure
    elif inject == "nan":
        c.rti.solver.qp = _FaultyQP(real, PROXQP.PROXQP_SOLVED, nan=True)
    else:
        c.rti.solver.qp = _FaultyQP(real, inject, nan=False)
    failures = []
    for k in (1, 2):  # two failed cycles in a row: the fallback walks along u_prev
        u_cmd = c.step(plant.x, t)
        assert c.prediction.status is expected
        _check_fallback(c, u_cmd, u_prev[k])
        failures.append(u_cmd)
        assert c.diagnostics.solver_failures == k
        assert c.diagnostics.consecutive_failures == k
        plant.step(u_cmd)
        t += c.period_s
    assert c.diagnostics.failure_statuses == {expected.value: 2}
    # Recovery.
    c.rti.solver.qp = real
    real.settings.max_iter = c.scenario.controller.qp.max_iter
    c.rti.solver.hard.qp.settings.max_iter = HARD_FIRST_MAX_ITER
    u_cmd = c.step(plant.x, t)
    assert c.prediction.status is SolveStatus.SOLVED
    assert c.diagnostics.consecutive_failures == 0 and c.diagnostics.solver_failures == 2
    assert np.all(np.isfinite(u_cmd))


def test_nan_state_estimate():
    _, c, plant, t = _fly_a_little()
    u_prev = c.prediction.u.copy()
    x_bad = plant.x.copy()
    x_bad[4] = np.nan
    u_cmd = c.step(x_bad, t)
    assert c.prediction.status is SolveStatus.NON_FINITE
    _check_fallback(c, u_cmd, u_prev[1])
    assert c.diagnostics.solver_failures == 1
    plant.step(u_cmd)
    x_inf = plant.x.copy()
    x_inf[7] = np.inf
    assert np.all(np.isfinite(c.step(x_inf, t + c.period_s)))
    assert c.prediction.status is SolveStatus.NON_FINITE
    plant.step(u_cmd)
    c.step(plant.x, t + 2 * c.period_s)
    assert c.prediction.status is SolveStatus.SOLVED
    assert np.all(np.isfinite(c.prediction.u))


# -- the tightening never makes the QP infeasible by itself ----------------------------------


def _lp_feasible(q, dx0, active):
    """An LP (HiGHS), independent of ProxQP: is the hard QP's constraint set non-empty?"""
    from scipy.optimize import linprog

    lo = (q.row_lower - q.C_x0 @ dx0)[active]
    hi = (q.row_upper - q.C_x0 @ dx0)[active]
    A = np.vstack([q.C[active][hi < 1e19], -q.C[active][lo > -1e19]])
    lp = linprog(np.zeros(q.H.shape[0]), A_ub=A,
                 b_ub=np.concatenate([hi[hi < 1e19], -lo[lo > -1e19]]),
                 bounds=np.column_stack([q.box_lower, q.box_upper]))
    return lp.status == 0


def _approaching_the_gap(rti, rho):
    """0.4 m before the footprint at 2 m/s, 0.2 m below the gap's centre: the rows are on."""
    x0 = hover_state([0.5, 0.0, 2.2])
    x0[3] = 2.0
    rti.reset_guess(x0)
    rti.x_bar[:, 0] = 0.5 + 2.0 * rti.dt_s * np.arange(rti.N + 1)
    return x0, rti.prepare(0.0, rho_u=rho)


def _rows_on(p):
    return (p.condensed.row_lower > -1e19) | (p.condensed.row_upper < 1e19)


def _strict(sc, strict=True):
    return sc.with_controller(replace_path(sc.controller, "strict", strict))


def _paper_rows(sc):
    """The aperture row (38) over the footprint only (aperture_lookahead_s 0): the scenes
    below are laid out for it (with the `aperture` controller's 0.1 s look-ahead the stages
    0.2 m before the footprint would need the gap's band at once, from 0.1 m below it)."""
    return sc.with_controller(replace_path(sc.controller, "aperture_lookahead_s", 0.0))


def test_a_qp_infeasible_only_by_the_tightening():
    """Strict (the paper): the cycle fails, no re-solve. Default: the soft rows would need a
    slack, so the QP is solved untightened, as standard MPC would solve it; the prepared QP
    becomes that QP, and its solution is the untightened QP's, with no slack."""
    sc = _paper_rows(load_scenario("aperture"))
    rho = np.full((sc.controller.horizon, 4), 0.2)
    rho[0] = 0.0
    strict = RTI(_strict(sc))
    x0, tightened = _approaching_the_gap(strict, rho)
    active = _rows_on(tightened)
    assert not _lp_feasible(tightened.condensed, np.zeros(13), active)
    reference = RTI(_strict(sc))
    _, untightened = _approaching_the_gap(reference, np.zeros_like(rho))
    assert _lp_feasible(untightened.condensed, np.zeros(13), active)
    sol, u, _ = strict.solve(x0)
    assert not sol.status.ok and not strict.last_solve_relaxed
    np.testing.assert_array_equal(u, tightened.u_bar)   # the fallback, not the iterate
    ref_sol, ref_u, _ = reference.solve(x0)
    assert ref_sol.status is SolveStatus.SOLVED

    soft = RTI(sc)
    _approaching_the_gap(soft, rho)
    sol, u, _ = soft.solve(x0)
    assert sol.status is SolveStatus.SOLVED and soft.last_solve_relaxed
    # the hard attempt reaches its cap here (ProxQP does not detect this infeasibility),
    # but its multipliers prove it (a Farkas test): the soft tightened QP, which could
    # only say so again, is skipped, and the untightened QP is solved hard
    assert soft.solver.certified_infeasible == 1 and soft.solver.soft_solves == 0
    np.testing.assert_array_equal(soft.prepared.rho_u, 0.0)
    assert sol.slack.max() < 1e-7
    np.testing.assert_allclose(u, ref_u, atol=1e-6)
    tol = 10 * sc.controller.qp.eps_abs                 # the QP tolerance, not more
    assert np.all(u >= sc.vehicle.input_min - tol) and np.all(u <= sc.vehicle.input_max + tol)


def test_the_next_infeasible_tightened_qp_is_proved_by_the_last_certificate():
    """`qp.reuse_certificate` (default): a tightened QP after one proved infeasible is first
    tested with the multipliers that proved it; they prove it infeasible too (an LP, HiGHS,
    agrees), so neither its hard attempt nor the soft QP is solved: one solve in the
    cycle, the untightened QP's, equal to quadprog's hard untightened QP to 1e-6. Counted
    from outside (the hard solver's calls): at d8cd9ca the second cycle tries the
    tightened QP hard again (two calls). Off: the hard attempt again, the same solution."""
    sc = _paper_rows(load_scenario("aperture"))
    rho = np.full((sc.controller.horizon, 4), 0.2)
    rho[0] = 0.0
    results = {}
    for reuse in (True, False):
        # without `qp.pair_certificate` (which proves this QP from its data alone: the
        # next test), so that the reused certificate is what decides
        controller = replace_path(sc.controller, "qp.pair_certificate", False)
        rti = RTI(sc.with_controller(replace_path(controller, "qp.reuse_certificate", reuse)))
        x0, _ = _approaching_the_gap(rti, rho)
        sol, u, _ = rti.solve(x0)
        assert sol.status is SolveStatus.SOLVED and rti.last_solve_relaxed
        # the next cycle: one step on along the plan, the same tubes
        x1 = rti.predicted_states(sol, align_dx0(rti, x0))[1]
        rti.shift(rti.predicted_states(sol, align_dx0(rti, x0)), u)
        p = rti.prepare(sc.controller.dt_s, rho_u=rho)
        q = dataclasses.replace(p.condensed, box_lower=p.condensed.box_lower.copy(),
                                box_upper=p.condensed.box_upper.copy())
        dx0 = x1 - p.x_bar[0]
        assert not _lp_feasible(q, dx0, _rows_on(p))     # the tightened QP: infeasible
        calls = _count_calls(rti.solver.hard)
        soft_before = rti.solver.soft_solves
        sol, u, _ = rti.solve(x1)
        assert sol.status is SolveStatus.SOLVED and rti.last_solve_relaxed
        assert rti.solver.soft_solves == soft_before and sol.slack.max() < 1e-7
        np.testing.assert_array_equal(rti.prepared.rho_u, 0.0)
        untightened = dataclasses.replace(q, box_lower=rti.prepared.condensed.box_lower,
                                          box_upper=rti.prepared.condensed.box_upper)
        np.testing.assert_allclose(sol.du, _hard_by_quadprog(untightened, dx0), atol=1e-6)
        results[reuse] = (len(calls), rti.solver.reused_certificates, u)
    assert results[True][:2] == (1, 1)       # the untightened QP only: the proof was reused
    assert results[False][:2] == (2, 0)      # the tightened attempt, then the untightened
    np.testing.assert_array_equal(results[True][2], results[False][2])


def test_the_first_infeasible_tightened_qp_is_proved_from_its_data():
    """`qp.pair_certificate` (default): the tightened QP of the aperture approach with tubes
    0.2 (infeasible: an LP, HiGHS, says so), with no earlier certificate, is proved
    infeasible from its data alone (one or two rows: `pair_certificate`, verified by the
    Farkas margin), so neither its hard attempt nor the soft QP is solved: one solve in
    the cycle, the untightened QP's, equal to quadprog's to 1e-6. Off: the hard attempt
    first (two solves), the same command. At 3f21d87 (no such setting) the cycle makes two
    calls."""
    sc = _paper_rows(load_scenario("aperture"))
    rho = np.full((sc.controller.horizon, 4), 0.2)
    rho[0] = 0.0
    results = {}
    for on in (True, False):
        rti = RTI(sc.with_controller(replace_path(sc.controller, "qp.pair_certificate", on)))
        x0, p = _approaching_the_gap(rti, rho)
        q = dataclasses.replace(p.condensed, box_lower=p.condensed.box_lower.copy(),
                                box_upper=p.condensed.box_upper.copy())
        dx0 = align_dx0(rti, x0)
        assert not _lp_feasible(q, dx0, _rows_on(p))       # the tightened QP: infeasible
        y = pair_certificate(q, dx0, 1e-7)
        assert y is not None and np.count_nonzero(y) <= 2
        assert infeasibility_margin(q, dx0, y, 1e-7) > 0.0
        calls = _count_calls(rti.solver.hard)
        sol, u, _ = rti.solve(x0)
        assert sol.status is SolveStatus.SOLVED and rti.last_solve_relaxed
        assert rti.solver.soft_solves == 0 and sol.slack.max() < 1e-7
        untightened = dataclasses.replace(q, box_lower=rti.prepared.condensed.box_lower,
                                          box_upper=rti.prepared.condensed.box_upper)
        np.testing.assert_allclose(sol.du, _hard_by_quadprog(untightened, dx0), atol=1e-6)
        results[on] = (len(calls), rti.solver.a_priori_certificates, u)
    assert results[True][:2] == (1, 1)     # the untightened QP only
    assert results[False][:2] == (2, 0)    # the tightened attempt, then the untightened
    np.testing.assert_array_equal(results[True][2], results[False][2])


def _lp_violation(C, lo, hi, bl, bu):
    """min t s.t. lo - t <= C du <= hi + t, bl <= du <= bu (HiGHS): > 0 iff infeasible."""
    from scipy.optimize import linprog

    n = C.shape[1]
    up, dn = hi < 1e19, lo > -1e19
    A = np.vstack([np.hstack([C[up], -np.ones((up.sum(), 1))]),
                   np.hstack([-C[dn], -np.ones((dn.sum(), 1))])])
    lp = linprog(np.r_[np.zeros(n), 1.0], A_ub=A, b_ub=np.r_[hi[up], -lo[dn]],
                 bounds=list(zip(bl, bu, strict=True)) + [(0.0, None)], method="highs")
    assert lp.status == 0
    return lp.x[-1]


def test_the_pair_certificate_proves_infeasible_qps_only():
    """`pair_certificate` against an LP (HiGHS) on random QPs (6 inputs, 5 rows, some with
    one side only, boxes not containing 0): a certificate is found only where the LP says
    the rows widened by 1e-7 cannot be met, and wherever two rows alone cannot be met
    by more than 1e-6 (an LP per pair), it finds one. Then the aperture approach, tubes
    0 to 0.3: proved exactly where the LP says infeasible (by more than 1e-6)."""
    rng = np.random.default_rng(1)
    slack, found, pairs = 1e-7, 0, 0
    for _ in range(400):
        n, m = 6, 5
        C = rng.standard_normal((m, n)) * (rng.random((m, n)) < 0.7)
        centre = rng.standard_normal(n)
        bl, bu = centre - rng.exponential(1.0, n), centre + rng.exponential(1.0, n)
        mid = C @ rng.uniform(bl, bu)
        lo = mid + rng.standard_normal(m) * 1.5 - rng.exponential(0.5, m)
        hi = lo + rng.exponential(1.0, m)
        lo[rng.random(m) < 0.3] = -1e20
        hi[rng.random(m) < 0.3] = 1e20
        q = SimpleNamespace(C=C, C_x0=np.zeros((m, 13)), row_lower=lo, row_upper=hi,
                            box_lower=bl, box_upper=bu)
        y = pair_certificate(q, np.zeros(13), slack)
        proved = y is not None and infeasibility_margin(q, np.zeros(13), y, slack) > 0.0
        if proved:
            assert _lp_violation(C, lo, hi, bl, bu) > slack
            found += 1
        two = max(_lp_violation(C[[i, j]], lo[[i, j]], hi[[i, j]], bl, bu)
                  for i in range(m) for j in range(i + 1, m))
        if two > 1e-6:
            pairs += 1
            assert proved
    assert pairs >= 40 and found >= pairs
    sc = _paper_rows(load_scenario("aperture"))
    infeasible = 0
    for tube in (0.0, 0.05, 0.1, 0.15, 0.2, 0.3):
        rho = np.full((sc.controller.horizon, 4), tube)
        rho[0] = 0.0
        rti = RTI(sc)
        _, p = _approaching_the_gap(rti, rho)
        q, on = p.condensed, _rows_on(p)
        t = _lp_violation(q.C[on], q.row_lower[on], q.row_upper[on], q.box_lower, q.box_upper)
        y = pair_certificate(q, np.zeros(13), slack)
        proved = y is not None and infeasibility_margin(q, np.zeros(13), y, slack) > 0.0
        assert proved == bool(t > 1e-6) or (proved and t > slack)
        infeasible += proved
    assert infeasible >= 2


def _count_calls(solver):
    """Record each call of solver.solve (from outside the code under test)."""
    calls, solve = [], solver.solve

    def counted(dx0, deadline=None):
        calls.append(1)
        return solve(dx0, deadline)

    solver.solve = counted
    return calls


def align_dx0(rti, x):
    return align_quaternion(x, rti.prepared.x_bar[0]) - rti.prepared.x_bar[0]


def _capped_hard_attempts(rti):
    """Cap the hard-first attempt at 1 outer iteration (it needs 2 here) and record how
    each attempt ended."""
    rti.solver.hard.qp.settings.max_iter = 1
    statuses, solve = [], rti.solver.hard.solve

    def recorded(dx0, deadline=None):
        sol = solve(dx0, deadline)
        statuses.append(sol.status)
        return sol

    rti.solver.hard.solve = recorded
    return statuses


@pytest.mark.parametrize("tube", [0.02, 0.05])
def test_a_feasible_tightened_qp_whose_hard_attempt_reaches_its_cap_keeps_its_tubes(tube):
    """A hard attempt that only reached its iteration cap proves nothing: the soft
    tightened QP decides, and its zero slack is the hard tightened QP's solution (exact
    penalty), kept tubes and all (until 9c3599e the cycle went to the untightened QP).
    Against quadprog's hard tightened QP, to 1e-6; an LP (HiGHS) says it is feasible."""
    sc = _paper_rows(load_scenario("aperture"))
    sc = sc.with_controller(replace_path(sc.controller, "qp.eps_abs", 1e-10))
    rho = np.full((sc.controller.horizon, 4), tube)
    rho[0] = 0.0
    rti = RTI(sc)
    x0, p = _approaching_the_gap(rti, rho)
    q = dataclasses.replace(p.condensed, box_lower=p.condensed.box_lower.copy(),
                            box_upper=p.condensed.box_upper.copy())
    assert _lp_feasible(q, np.zeros(13), _rows_on(p))
    statuses = _capped_hard_attempts(rti)
    sol, u, dx0 = rti.solve(x0)
    assert statuses == [SolveStatus.MAX_ITER]          # one attempt, capped, no re-solve
    assert sol.status is SolveStatus.SOLVED and not rti.last_solve_relaxed
    assert rti.solver.soft_solves == 1 and sol.slack.max() <= 1e-7
    np.testing.assert_array_equal(rti.prepared.rho_u, rho)      # the tubes are kept
    assert rti.prepared.condensed is p.condensed
    np.testing.assert_array_equal(p.condensed.box_upper, q.box_upper)
    reference = _hard_by_quadprog(q, dx0)
    np.testing.assert_allclose(sol.du, reference, atol=1e-6)
    np.testing.assert_allclose(u, p.u_bar + reference.reshape(-1, 4), atol=1e-6)
    assert np.abs(sol.row_multipliers).max() > 1.0       # the rows are active: not trivial


def test_a_feasible_tightened_qp_declared_primal_infeasible_keeps_its_tubes():
    """ProxQP's hard attempt declares feasible QPs primal infeasible (eps_primal_inf 1e-4):
    from the 60th cycle of ST-MPC's nominal track-keep-out flight on, most tightened QPs
    (an LP says they are feasible). Such an attempt proves nothing either: the soft
    tightened QP's zero slack is kept, tubes and all, and equals quadprog's hard
    tightened QP to 1e-6 (until 9c3599e the cycle went to the untightened QP)."""
    sc = load_scenario("track-keep-out")
    c = make_controller("st-mpc", sc)
    rti = c.rti
    plant = Plant(sc.vehicle, c.period_s, hover_state(sc.start),
                  floor_z_m=sc.envelope.floor_z_m)
    c.initialize(plant.x, 0.0)
    statuses, solve, rti_solve, seen = [], rti.solver.hard.solve, rti.solve, {}

    def recorded(dx0, deadline=None):
        sol = solve(dx0, deadline)
        statuses.append(sol.status)
        return sol

    def recorded_rti(x_hat, deadline=None):
        q = rti.prepared.condensed
        seen["qp"] = dataclasses.replace(q, box_lower=q.box_lower.copy(),
                                         box_upper=q.box_upper.copy())
        seen["rho"] = rti.prepared.rho_u.copy()
        seen["out"] = rti_solve(x_hat, deadline)
        return seen["out"]

    rti.solver.hard.solve, rti.solve = recorded, recorded_rti
    for k in range(150):
        statuses.clear()
        u = c.feedback(plant.x, k * c.period_s)
        if statuses and statuses[0] is SolveStatus.PRIMAL_INFEASIBLE:
            break
        c.prepare()
        plant.step(u)
    else:
        raise AssertionError("no tightened QP declared primal infeasible")
    sol, u, dx0 = seen["out"]
    q = seen["qp"]
    assert np.any(seen["rho"] > 0.0) and _lp_feasible(q, dx0, _rows_on(rti.prepared))
    assert statuses == [SolveStatus.PRIMAL_INFEASIBLE]     # no untightened re-solve
    assert sol.status is SolveStatus.SOLVED and not rti.last_solve_relaxed
    assert sol.slack.max() <= 1e-7
    np.testing.assert_array_equal(rti.prepared.rho_u, seen["rho"])   # tubes kept
    np.testing.assert_allclose(sol.du, _hard_by_quadprog(q, dx0), atol=1e-6)
    assert c.diagnostics.relaxed_solves == 0


def test_the_farkas_test_proves_infeasible_qps_only():
    """`infeasibility_margin` > 0 only where an LP (HiGHS) says the QP is infeasible:
    the tightened aperture QPs with tubes 0.15 and 0.2 (infeasible: proved by the capped
    attempt's multipliers) and 0.02, 0.05 (feasible: no y proves them infeasible, tried
    with the attempt's multipliers and 300 random y); and the widening by `slack` counts:
    a proof of infeasibility by 1e-7 is no proof of infeasibility by 1e3."""
    sc = _paper_rows(load_scenario("aperture"))
    rng = np.random.default_rng(0)
    for tube, infeasible in ((0.02, False), (0.05, False), (0.15, True), (0.2, True)):
        rho = np.full((sc.controller.horizon, 4), tube)
        rho[0] = 0.0
        rti = RTI(sc)
        rti.solver.hard.qp.settings.max_iter = 1000 if infeasible else 1   # both fail
        x0, p = _approaching_the_gap(rti, rho)
        q = p.condensed
        dx0 = np.zeros(13)
        assert _lp_feasible(q, dx0, _rows_on(p)) is not infeasible
        attempt = rti.solver.hard.solve(dx0)
        assert not attempt.status.ok
        margin = infeasibility_margin(q, dx0, attempt.row_multipliers, 1e-7)
        assert (margin > 0.0) is infeasible
        if infeasible:
            assert infeasibility_margin(q, dx0, attempt.row_multipliers, 1e3) < 0.0
        else:
            for _ in range(300):
                y = rng.standard_normal(len(q.row_lower)) * rng.exponential(100.0)
                assert infeasibility_margin(q, dx0, y) <= 0.0


def test_an_infeasible_tightened_qp_whose_hard_attempt_reaches_its_cap_drops_its_tubes():
    """The same capped attempt on a tightened QP that is infeasible (an LP says so): the
    soft tightened QP needs a slack, and the cycle goes to the untightened QP, as before
    (`qp.pair_certificate` off: it would prove this QP infeasible before any attempt)."""
    sc = _paper_rows(load_scenario("aperture"))
    sc = sc.with_controller(replace_path(sc.controller, "qp.pair_certificate", False))
    rho = np.full((sc.controller.horizon, 4), 0.15)
    rho[0] = 0.0
    rti = RTI(sc)
    x0, p = _approaching_the_gap(rti, rho)
    assert not _lp_feasible(p.condensed, np.zeros(13), _rows_on(p))
    statuses = _capped_hard_attempts(rti)
    sol, u, _ = rti.solve(x0)
    assert statuses == [SolveStatus.MAX_ITER, SolveStatus.MAX_ITER]   # tightened, untightened
    assert sol.status is SolveStatus.SOLVED and rti.last_solve_relaxed
    np.testing.assert_array_equal(rti.prepared.rho_u, 0.0)
    assert sol.slack.max() <= 1e-7


def test_a_qp_infeasible_with_nominal_bounds_too():
    sc = load_scenario("aperture")

    def prepared(rti):
        x0 = hover_state([0.6, 0.0, 2.1])
        x0[3] = 3.0
        rti.reset_guess(x0)
        rti.x_bar[:, 0] = 0.6 + 3.0 * rti.dt_s * np.arange(rti.N + 1)
        rho = np.full((rti.N, 4), 0.2)
        rho[0] = 0.0
        return x0, rti.prepare(0.0, rho_u=rho)

    strict = RTI(_strict(sc))
    x0, p = prepared(strict)
    untightened = dataclasses.replace(p.condensed,
                                      box_lower=(sc.vehicle.input_min - p.u_bar).ravel(),
                                      box_upper=(sc.vehicle.input_max - p.u_bar).ravel())
    assert not _lp_feasible(untightened, np.zeros(13), _rows_on(p))
    sol, u, _ = strict.solve(x0)
    assert not sol.status.ok and not strict.last_solve_relaxed
    np.testing.assert_array_equal(u, p.u_bar)        # the fallback, never the failed iterate
    soft = RTI(sc)
    x0, _ = prepared(soft)
    sol, u, _ = soft.solve(x0)
    assert sol.status is SolveStatus.SOLVED and sol.slack.max() > 1e-3
