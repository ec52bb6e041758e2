"""Tubes (Sect. II-A/B, (40)) and how the controller applies them to the next QP."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import flightctl
from flightctl.model import NU, POS, hover_state
from flightctl.qp import SolveStatus
from flightctl.tubes import (
    TubeKernel,
    cap_radii,
    sensitivity_tubes,
    task_tube_radii,
    zoro_tubes,
)
from sitl.closed_loop import fly
from sitl.plant import Plant

ACTIVE_TOL = 1e-7


def cycles(scenario, kind: str, n: int, dp=None, include_init=False, **overrides):
    """Closed loop for n cycles; yields (k, controller, solved PreparedQP, QPSolution) after
    each preparation phase (controller.prediction is then the plan of the solved QP, and
    controller.rti.prepared the QP of the next cycle). With include_init, first yields
    (-1, controller, None, None) right after `initialize` (Alg. 1, L1-L4)."""
    c = flightctl.make_controller(kind, scenario, **overrides)
    x = hover_state(scenario.start)
    plant = Plant(scenario.vehicle, c.period_s, x, dp, aperture=scenario.aperture)
    c.initialize(x, 0.0)
    if include_init:
        yield -1, c, None, None
    for k in range(n):
        u = c.feedback(x, k * c.period_s)
        solved, sol = c.rti.prepared, c._solution[0]
        c.prepare()
        yield k, c, solved, sol
        x = plant.step(u).x


def reference_sensitivity_tubes(A, B, M, F, W):
    """(8)-(9), (19) written out: plain loops, no einsum, no broadcasting tricks."""
    N, nx, n_p = A.shape[0], A.shape[1], M.shape[2]
    Pi = [np.zeros((nx, n_p))]
    Theta, rho = [], np.zeros((N, F.shape[1]))
    for i in range(N):
        Theta.append(F[i] @ Pi[i])
        Pi.append((A[i] + B[i] @ F[i]) @ Pi[i] + M[i])
        K_u = Theta[i] @ np.diag(W) @ Theta[i].T
        for j in range(F.shape[1]):
            rho[i, j] = np.sqrt(K_u[j, j])
    tube = [Pi[i][0:3] @ np.diag(W) @ Pi[i][0:3].T for i in range(N + 1)]
    return np.array(Pi), np.array(Theta), rho, np.array(tube)


def reference_zoro(A, B, M, K, W):
    """(40) written out: Sigma_{i+1} = (A+BK) Sigma (A+BK)' + M W M', Sigma_0 = 0,
    rho_j = sqrt(e_j' K Sigma K' e_j)."""
    N, nx = A.shape[0], A.shape[1]
    Sigma = [np.zeros((nx, nx))]
    rho = np.zeros((N, K.shape[0]))
    for i in range(N):
        for j in range(K.shape[0]):
            e = np.zeros(K.shape[0])
            e[j] = 1.0
            rho[i, j] = np.sqrt(max(e @ K @ Sigma[i] @ K.T @ e, 0.0))
        closed = A[i] + B[i] @ K
        noise = M[i] @ np.diag(W) @ M[i].T
        Sigma.append(closed @ Sigma[i] @ closed.T + noise)
    return np.array(Sigma), rho


# -- 4. rho_0 = 0 and tubes that grow from zero ----------------------------------------------

@pytest.mark.parametrize("kind, alignment", [("st-mpc", "index"), ("st-mpc", "time"),
                                             ("zoro", "index")])
def test_first_stage_radius_is_zero_and_tubes_start_from_zero(kind, alignment):
    sc = flightctl.load_scenario("track-A")
    W = np.square(sc.controller.param_deviation_max)
    u_min, u_max = sc.vehicle.input_min, sc.vehicle.input_max
    for k, c, solved, sol in cycles(sc, kind, 40, tube_alignment=alignment):
        assert sol.status.ok
        pred, nxt = c.prediction, c.rti.prepared
        assert np.all(pred.rho_u[0] == 0.0), k
        # the next QP's first input sees the nominal bounds, later ones the tightened ones
        np.testing.assert_array_equal(nxt.rho_u, pred.rho_u)
        np.testing.assert_allclose(nxt.condensed.box_lower[:NU], u_min - nxt.u_bar[0],
                                   atol=1e-15)
        np.testing.assert_allclose(nxt.condensed.box_upper[:NU], u_max - nxt.u_bar[0],
                                   atol=1e-15)
        np.testing.assert_allclose(nxt.condensed.box_lower[NU:],
                                   (u_min + pred.rho_u[1:] - nxt.u_bar[1:]).ravel(),
                                   atol=1e-15)
        # Pi_0 = 0: no position spread at stage 0; stage 1 is one step of M_0 alone.
        # Time-aligned tubes (tube_alignment: time): the next QP starts from a known state
        # at the plan's stage 1, so its stage 1 is one step of the plan's M_1, its input
        # tube there F~_2 M_1, and the plan's tube is zero at stages 0 and 1
        s = 1 if alignment == "time" else 0
        np.testing.assert_array_equal(pred.position_tube[:1 + s], np.zeros((1 + s, 3, 3)))
        F1 = pred.gains[1 + s]
        Pi1 = solved.M[s]
        expected = np.sqrt(np.diag(F1 @ Pi1 @ np.diag(W) @ Pi1.T @ F1.T))
        free = np.linalg.norm(F1 @ Pi1, axis=1) > 1e-12
        assert np.all(pred.rho_u[1][free] > 0), k
        np.testing.assert_allclose(pred.rho_u[1], np.minimum(expected, c.rho_cap),
                                   rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(pred.position_tube[1 + s],
                                   Pi1[POS] @ np.diag(W) @ Pi1[POS].T, rtol=1e-10, atol=1e-18)
        if kind == "zoro":
            np.testing.assert_array_equal(pred.gains[0], c.zoro_gain)
            assert np.all(free)


# -- 5. ST-MPC-LQR == ST-MPC when no inequality is active ------------------------------------

def test_lqr_variant_equals_st_mpc_without_active_constraints():
    sc = flightctl.load_scenario("track-A")
    gentle = dataclasses.replace(sc, speed_m_s=0.05)   # hover regulation, slowly moving
    # both from the paper's start (L1-L4): the initial tube iterations are ST-MPC's own
    # (with no bound active they still move the gains by up to 4e-6: one more
    # Gauss-Newton iteration at x0)
    runs = {kind: list((k, c.prediction, sol) for k, c, _, sol
                       in cycles(gentle, kind, 30, initial_tube_iterations=0))
            for kind in ("st-mpc", "st-mpc-lqr")}
    for (k, p, sol), (_, p_lqr, sol_lqr) in zip(runs["st-mpc"], runs["st-mpc-lqr"],
                                                strict=True):
        for s in (sol, sol_lqr):
            assert s.status.ok
            assert np.abs(s.box_multipliers).max() < ACTIVE_TOL, k
        np.testing.assert_allclose(p_lqr.gains, p.gains, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(p_lqr.rho_u, p.rho_u, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(p_lqr.u, p.u, rtol=1e-9, atol=1e-12)


# -- 6. reference implementations of (8)-(9), (19) and (40) ---------------------------------

def _real_qp_and_gains(kind: str, k_stop: int, **overrides):
    sc = flightctl.load_scenario("track-A")
    for k, c, solved, _ in cycles(sc, kind, k_stop + 1, **overrides):
        if k == k_stop:
            return sc, c, solved


@pytest.mark.parametrize("k_stop", [3, 40])   # saturated start-up, and cruising
def test_sensitivity_tubes_match_plain_loops(k_stop):
    sc, c, qp = _real_qp_and_gains("st-mpc", k_stop)
    W = np.square(sc.controller.param_deviation_max)
    F = c.prediction.gains
    Pi, Theta, rho, tube = reference_sensitivity_tubes(qp.A, qp.B, qp.M, F, W)
    scale = np.abs(Pi).max()
    # numpy, and the generated C (dense; with A's pattern: the controller's, what flies)
    for tubes in (sensitivity_tubes(qp.A, qp.B, qp.M, F, W),
                  TubeKernel(c.N)(qp.A, qp.B, qp.M, F, W),
                  c.tube_kernel(qp.A, qp.B, qp.M, F, W)):
        np.testing.assert_allclose(tubes.state_sensitivity, Pi, rtol=1e-12,
                                   atol=1e-14 * scale)
        np.testing.assert_allclose(tubes.input_sensitivity, Theta, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(tubes.rho_u, rho, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(tubes.position_tube, tube, rtol=1e-12, atol=1e-18)
        cov = [Pi[i] @ np.diag(W) @ Pi[i].T for i in range(c.N + 1)]
        np.testing.assert_allclose(tubes.state_covariance, cov, rtol=1e-12,
                                   atol=1e-14 * scale**2)
    assert np.all(Pi[0] == 0) and np.all(rho[0] == 0)
    # a second call with other data overwrites nothing the first returned
    first = c.tube_kernel(qp.A, qp.B, qp.M, F, W)
    c.tube_kernel(qp.A, qp.B, 2 * qp.M, F, W)
    np.testing.assert_allclose(first.rho_u, rho, rtol=1e-12, atol=1e-15)
    # the controller applied exactly these radii, capped (index alignment, the default:
    # along the solved plan's stages 0..N-1)
    np.testing.assert_allclose(c.prediction.rho_u, np.minimum(rho, c.rho_cap), rtol=1e-12)
    # time alignment: along the stages 1..N that the next QP tightens, the last held
    def advanced(a):
        return np.array([a[min(i + 1, len(a) - 1)] for i in range(len(a))])

    _, c_time, qp_time = _real_qp_and_gains("st-mpc", k_stop, tube_alignment="time")
    rho_time = reference_sensitivity_tubes(
        *(advanced(a) for a in (qp_time.A, qp_time.B, qp_time.M, c_time.prediction.gains)),
        W)[2]
    np.testing.assert_allclose(c_time.prediction.rho_u, np.minimum(rho_time, c.rho_cap),
                               rtol=1e-12, atol=1e-15)
    unshifted = reference_sensitivity_tubes(qp_time.A, qp_time.B, qp_time.M,
                                            c_time.prediction.gains, W)[2]
    assert np.abs(rho_time - unshifted).max() > 1e-3 * rho_time.max()   # else vacuous
    # task tube of z_{i+1} by (10): sqrt(e_z' Pi_{i+1} W Pi_{i+1}' e_z)
    rho_z = [np.sqrt(Pi[i + 1][2] @ np.diag(W) @ Pi[i + 1][2]) for i in range(c.N)]
    np.testing.assert_allclose(task_tube_radii(tubes.state_sensitivity, W, 2), rho_z,
                               rtol=1e-12)


def test_zoro_tubes_match_plain_loops():
    sc, c, qp = _real_qp_and_gains("zoro", 40)
    W = np.square(sc.controller.param_deviation_max)
    tubes = zoro_tubes(qp.A, qp.B, qp.M, c.zoro_gain, W)
    Sigma, rho = reference_zoro(qp.A, qp.B, qp.M, c.zoro_gain, W)
    np.testing.assert_allclose(tubes.rho_u, rho, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(tubes.position_tube, Sigma[:, 0:3, 0:3], rtol=1e-10,
                               atol=1e-18)
    assert np.all(rho[0] == 0) and rho[1].min() > 0
    np.testing.assert_allclose(c.prediction.rho_u, np.minimum(rho, c.rho_cap), rtol=1e-10)


def test_cap_radii_counts_and_clips():
    rho = np.array([[0.0, 0.1, 0.3], [0.25, 0.2, 0.5]])
    capped, n = cap_radii(rho, 0.25)
    np.testing.assert_array_equal(capped, [[0.0, 0.1, 0.25], [0.25, 0.2, 0.25]])
    assert n == 2   # 0.25 is at the cap, not above it


# -- 7. tightening never makes the QP infeasible by itself -----------------------------------

DP_LARGE = (0.04, -0.04, 0.02, 0.1)


def test_tightening_keeps_the_qp_feasible_after_a_hard_start():
    sc = flightctl.load_scenario("track-B")
    W = np.square(sc.controller.param_deviation_max)
    u_min, u_max = sc.vehicle.input_min, sc.vehicle.input_max
    counted = 0
    for k, c, solved, sol in cycles(sc, "st-mpc", 60, dp=np.array(DP_LARGE), include_init=True):
        if k < 0:   # the tubes of the initial solve (L2) are counted too
            counted = c.prediction.capped_radii
            assert c.diagnostics.capped_radii == counted
            continue
        assert sol.status is SolveStatus.SOLVED, (k, sol.status)
        nxt = c.rti.prepared
        assert np.all(u_min + nxt.rho_u <= u_max - nxt.rho_u), k
        assert np.all(nxt.condensed.box_lower <= nxt.condensed.box_upper), k
        # capped entries: recount from the uncapped radii of the QP just solved
        raw = sensitivity_tubes(solved.A, solved.B, solved.M, c.prediction.gains, W).rho_u
        n_capped = int(np.count_nonzero(raw > c.rho_cap))
        assert c.prediction.capped_radii == n_capped, k
        np.testing.assert_allclose(nxt.rho_u, np.minimum(raw, c.rho_cap), rtol=1e-12)
        counted += n_capped
        assert c.diagnostics.capped_radii == counted, k
        assert c.diagnostics.solver_failures == 0
    assert counted > 0, "the hard start should hit the cap (else this test checks nothing)"


@pytest.mark.slow
def test_whole_track_b_with_large_dp_has_no_solver_failure():
    sc = flightctl.load_scenario("track-B")
    c = flightctl.make_controller("st-mpc", sc)
    result = fly(sc, c, dp=DP_LARGE)
    assert result.success, result.failure_reason
    assert result.solver_failures == 0
    assert result.capped_radii == c.diagnostics.capped_radii > 0


# -- 7. the first QP of ST-MPC: tubes from the problem they tighten ------------------------

def _first_qp(kind: str, iterations: int, deadline=None, **overrides):
    sc = flightctl.load_scenario("track-A")     # starts with two rotors saturated
    c = flightctl.make_controller(kind, sc, initial_tube_iterations=iterations, **overrides)
    c.initialize(hover_state(sc.start), 0.0, deadline=deadline)
    return c


def test_initial_tube_iterations_converge_st_mpc_first_command():
    # The reference is the fixed point, many iterations (L1-L4 alone is one Gauss-Newton step
    # of the tightened problem from the untightened optimum, with tubes from an active set
    # that has no tightened bound in it)
    x0 = hover_state(flightctl.load_scenario("track-A").start)

    def first_command(c):
        sol, u, _ = c.rti.solve(x0)
        assert sol.status.ok
        return u[0]

    fixed_point = first_command(_first_qp("st-mpc", 10))
    paper, default = _first_qp("st-mpc", 0), _first_qp("st-mpc", 2)
    far = np.abs(first_command(paper) - fixed_point).max()
    near = np.abs(first_command(default) - fixed_point).max()
    assert far > 0.05            # the start-up this is about (u in model units, 0..1.21)
    assert near < 0.1 * far, (near, far)
    # the tubes of the untightened solution are capped almost everywhere at this start
    assert paper.prediction.capped_radii > 3 * default.prediction.capped_radii
    # radii replaced before flying are not counted
    assert default.diagnostics.capped_radii == default.prediction.capped_radii
    assert default.diagnostics.cycles == 0 and default.diagnostics.solver_failures == 0
    # every QP still starts from the nominal bounds (rho_0 = 0)
    assert np.all(default.rti.prepared.rho_u[0] == 0.0)


@pytest.mark.parametrize("kind", ["mpc", "st-mpc-lqr", "zoro"])
def test_initial_tube_iterations_are_st_mpc_only(kind):
    # their tube gains use no active set: L1-L4 as the paper (to the round-off of the
    # multi-threaded BLAS; the iterations move the radii by up to 0.36)
    a, b = _first_qp(kind, 0), _first_qp(kind, 5)
    np.testing.assert_allclose(a.rti.prepared.rho_u, b.rti.prepared.rho_u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.rti.prepared.u_bar, b.rti.prepared.u_bar, rtol=0, atol=1e-12)


def test_initial_tube_iterations_take_no_estimator_sample_and_keep_the_deadline():
    from flightctl.deadline import Deadline

    c = _first_qp("st-mpc", 2, **{"estimation.enabled": True})
    est, prior = c.estimator, _first_qp("st-mpc", 0, **{"estimation.enabled": True}).estimator
    np.testing.assert_array_equal(est.p_hat, prior.p_hat)
    np.testing.assert_array_equal(est.covariance, prior.covariance)
    # no time left after L1's first iteration (a re-initialisation in flight): the first
    # QP of L1-L4 under the same deadline
    late = _first_qp("st-mpc", 2, deadline=Deadline(-1.0))
    paper = _first_qp("st-mpc", 0, deadline=Deadline(-1.0))
    np.testing.assert_allclose(late.rti.prepared.rho_u, paper.rti.prepared.rho_u,
                               rtol=0, atol=1e-12)
    assert np.abs(late.rti.prepared.rho_u - c.rti.prepared.rho_u).max() > 1e-3
