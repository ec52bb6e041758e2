"""`estimation.tube_learning: estimator-gain` (issue 13, docs/results/wave3/s14-pair): the
input tubes of the adaptive loop, Theta_i = F~_i Pi_i + G (I - Phi_{i-1}) L.

Each half against something its code did not produce:

* G = du_0/dp_hat (`gains.model_sensitivity`, an affine Riccati recursion) against a dense
  KKT solve of the same equality-constrained LQ problem with the shifted defects and
  input reference;
* I - Phi_j (`estimation.learned_fraction`) against the filter itself, fed exact samples
  of a plant at p_hat + dp;
* the tubes against the Monte Carlo of the adaptive closed loop (tests/test_coverage.py's,
  the rollouts' estimators running), with s12-trackB's pair where the fixed-model tubes
  miss (stage 4 89.5 %).
"""

from __future__ import annotations

import numpy as np
import pytest

import flightctl
from flightctl.config import ConfigError
from flightctl.estimation import hover_input, learned_fraction, param_step
from flightctl.gains import model_sensitivity, regularised_stage_hessians
from flightctl.model import NU, NX, hover_state
from sitl.plant import Plant

PAIR = {"estimation.first_sample_feedback": "model",
        "estimation.exact_sample_noise": "model_error_std"}
LEARNING = {"estimation.enabled": True, "estimation.tube_learning": "estimator-gain"}


def _gain_problem_in_flight(cycles: int = 60):
    sc = flightctl.load_scenario("track-A")
    c = flightctl.make_controller("st-mpc", sc, **{"estimation.enabled": True})
    x = hover_state(sc.start)
    plant = Plant(sc.vehicle, c.period_s, x)
    c.initialize(x, 0.0)
    for k in range(cycles):
        u = c.feedback(x, k * c.period_s)
        c.prepare()
        x = plant.step(u).x
    return sc, c


def _dense_first_input(A, B, Q, R, c, g):
    """u_0 of min sum_i 1/2 x_i'Q_i x_i + 1/2 u_i'R_i u_i + g_i'u_i + 1/2 x_N'Q_N x_N s.t.
    x_{i+1} = A_i x_i + B_i u_i + c_i, x_0 = 0: one dense KKT solve."""
    N = A.shape[0]
    nz = N * (NU + NX)                   # z = (u_0, x_1, u_1, x_2, ..., u_{N-1}, x_N)
    H, h = np.zeros((nz, nz)), np.zeros(nz)
    E, e = np.zeros((N * NX, nz)), np.zeros(N * NX)

    def u_at(i):
        return slice(i * (NU + NX), i * (NU + NX) + NU)

    def x_at(i):             # x_i, i >= 1
        start = (i - 1) * (NU + NX) + NU
        return slice(start, start + NX)

    for i in range(N):
        H[u_at(i), u_at(i)] = R[i]
        h[u_at(i)] = g[i]
        H[x_at(i + 1), x_at(i + 1)] = Q[i + 1]
        rows = slice(i * NX, (i + 1) * NX)
        E[rows, x_at(i + 1)] = np.eye(NX)
        E[rows, u_at(i)] = -B[i]
        if i > 0:
            E[rows, x_at(i)] = -A[i]
        e[rows] = c[i]
    kkt = np.block([[H, E.T], [E, np.zeros((N * NX, N * NX))]])
    z = np.linalg.solve(kkt, np.concatenate([-h, e]))
    return z[u_at(0)]


def test_model_sensitivity_equals_a_dense_kkt_solve_of_the_gain_problem():
    sc, c = _gain_problem_in_flight()
    A, B, Hx, Hu, active, varrho = c.last_gain_problem
    M = c._tube_source[0].M
    U = np.zeros((NU, 4))
    U[:, 3] = hover_input(sc.vehicle, 1.0) - hover_input(sc.vehicle, 0.0)
    G = model_sensitivity(A, B, Hx, Hu, active, varrho, M, U)
    Q, R = regularised_stage_hessians(Hx, Hu, active, varrho)
    dense = np.column_stack([
        _dense_first_input(A, B, Q, R, M[:, :, i], -(Hu @ U[:, i])) for i in range(4)])
    assert np.abs(dense).max() > 0.1                     # the model moves the input
    assert np.allclose(G, dense, rtol=1e-6, atol=1e-8 * np.abs(dense).max()), G - dense


@pytest.mark.parametrize("overrides", [{}, PAIR], ids=["default", "pair"])
def test_learned_fraction_is_what_the_filter_learns_from_exact_samples(overrides):
    sc = flightctl.load_scenario("track-A")
    c = flightctl.make_controller("st-mpc", sc, **{"estimation.enabled": True, **overrides})
    est = c.estimator
    step = param_step(sc.vehicle, c.period_s)
    rng = np.random.default_rng(4)
    p_hat = est.p_hat.copy()
    dp = 1e-3 * np.sqrt(np.diag(est.covariance)) * rng.standard_normal(4)   # linear regime
    P0 = est.covariance.copy()
    x, n = hover_state(sc.start), 12
    u_h = hover_input(sc.vehicle, p_hat[3])
    Ms, learned = [], []
    for _ in range(n):
        u = u_h + 0.1 * rng.standard_normal(NU)          # attitude changes: gz visible too
        x_next = np.array(step(x, u, p_hat + dp)[0]).ravel()
        Ms.append(np.array(step(x, u, p_hat)[1]))
        est.update(x, u, x_next)
        learned.append(est.p_hat - p_hat)
        x = x_next
    assert est.jumps == 0
    predicted = learned_fraction(P0, np.array(Ms + [Ms[-1]]), est.inv_noise,
                                 est.process_noise)[1:n + 1] @ dp
    scale = np.sqrt(dp @ np.linalg.solve(P0, dp))
    error = [np.sqrt(d @ np.linalg.solve(P0, d)) / scale for d in np.array(learned) - predicted]
    assert np.linalg.norm(learned[-1]) > 0.1 * np.linalg.norm(dp)        # it did learn
    # the iterated update stops once a step is below 1 % of the posterior std (STEP_TOL_STD)
    assert max(error) < 1e-2, error


def test_tube_learning_is_checked():
    sc = flightctl.load_scenario("track-A")
    with pytest.raises(ConfigError, match="tube_learning"):
        flightctl.make_controller("st-mpc", sc, **{"estimation.tube_learning": "on"})


def test_tube_learning_widens_the_tubes_only_where_the_estimate_moves():
    # stage 1's QP is built before any new sample: its radius is the fixed-model one; from
    # stage 2 on the learned part adds; off, the tubes are the kernel's
    from flightctl.tubes import sensitivity_tubes

    sc, c = _gain_problem_in_flight()
    qp, gains, shift = c._tube_source
    fixed = sensitivity_tubes(qp.A, qp.B, qp.M @ c.param_factor, gains, np.ones(4))
    kernel = c._tubes(qp, gains, shift)
    assert np.allclose(kernel.rho_u, fixed.rho_u, rtol=1e-9, atol=1e-15)
    # the same solved QP and gains with the setting switched on (this controller's own copy
    # of the config; a new controller would fly another history)
    c.scenario.controller.estimation.__dict__["tube_learning"] = "estimator-gain"
    learning = c._tubes(qp, gains, shift)
    assert np.array_equal(learning.rho_u[:2], fixed.rho_u[:2])
    assert np.abs(learning.rho_u[2:] - fixed.rho_u[2:]).max() > 0


@pytest.mark.slow
def test_learning_tubes_cover_the_adaptive_closed_loop_with_the_pair():
    from flightctl.coverage import format_coverage, measure_coverage_estimated

    sc = flightctl.load_scenario("track-A")
    r = measure_coverage_estimated(sc, "st-mpc", 2.0, samples=50,
                                   rollout_estimator="running", **PAIR, **LEARNING)
    print("\n" + format_coverage(r))
    N = len(r.per_stage)
    assert r.failed == 0 and r.per_stage[0] == 1.0
    assert r.per_stage[1:N // 2 + 1].min() >= 0.90, r.per_stage
    ratio = r.deviation_max[1:] / r.rho_max[1:]
    assert ratio[:N // 2].max() >= 0.5, ratio     # not vacuous
