"""The moving-horizon start of the joint filter (`estimation.mhe_start_samples`), judged
against scipy's least squares on the same MAP objective, the true p, and the filter it
hands over to. The data come from the controller's own discrete model with the true p
(test_joint_estimation's generator), with the odometry noise of `flightctl sitl --noise`.
"""

import numpy as np
import scipy.optimize
from test_estimation import DELTA, DT, P_TRUE, VEHICLE, _rocking, _stabiliser
from test_joint_estimation import NOISE, PER_COMPONENT, _joint

from flightctl.config import EstimationConfig
from flightctl.estimation import OneStepModel, make_estimator
from flightctl.model import continuous_dynamics, hover_state, rk4

NX = 13
SHORT = {"mhe_start_samples": 5, "mhe_cycle_steps": 2}   # the short start (s11-start)


def _data(rng, steps, p, noise=PER_COMPONENT):
    """(Y (steps + 1, 13), U (steps, 4)): noisy estimates of the model's own trajectory."""
    plant = OneStepModel(VEHICLE, DT)
    x = hover_state([0.0, 0.0, 1.0])
    ys, us = [x + noise * rng.normal(size=13)], []
    for k in range(steps):
        u = _stabiliser(x, p, rng, tilt_rad=_rocking(k))
        plant(x, u, p)
        x = plant.x_next.copy()
        us.append(u)
        ys.append(x + noise * rng.normal(size=13))
    return np.array(ys), np.array(us)


def _feed(est, Y, U, upto):
    for k in range(upto):
        est.update(Y[k], U[k], Y[k + 1])


def _least_squares(Y, U, k, p_prior, P_prior):
    """The MAP of (x_0, p) from y_0..y_k by scipy (its own iteration and finite-difference
    Jacobian) through the controller's RK4 model; (z, covariance (J'J)^-1 of z)."""
    f = rk4(continuous_dynamics(VEHICLE), DT, 1, "f")
    L_inv = np.linalg.inv(np.linalg.cholesky(P_prior))
    sigma = PER_COMPONENT

    def residuals(z):
        x, p, out = z[:NX], z[NX:], [(Y[0] - z[:NX]) / sigma]
        for j in range(k):
            x = np.array(f(x, U[j], p)).ravel()
            y = Y[j + 1].copy()
            if y[6:10] @ x[6:10] < 0:
                y[6:10] *= -1
            out.append((y - x) / sigma)
        out.append(L_inv @ (p - p_prior))
        return np.concatenate(out)

    z0 = np.r_[Y[0], p_prior]
    res = scipy.optimize.least_squares(residuals, z0, jac="3-point", method="lm",
                                       x_scale=np.r_[sigma, np.sqrt(np.diag(P_prior))],
                                       xtol=1e-14, ftol=1e-14, gtol=1e-14)
    J = res.jac
    return res.x, np.linalg.inv(J.T @ J), f


def test_mhe_start_is_the_map_of_scipy_least_squares():
    """At every window length checked, the estimator's (x_k, p) and its covariance are the
    batch MAP that scipy finds on the same objective, to tight tolerance."""
    rng = np.random.default_rng(5)
    p_true = P_TRUE + np.array([0.3, -0.4, 0.2, 0.5]) * DELTA
    Y, U = _data(rng, 12, p_true)
    for k in (1, 4, 12):
        est = _joint(mhe_start_samples=12, mhe_cycle_steps=0)
        p_prior, P_prior = est.p_hat.copy(), est.covariance.copy()
        _feed(est, Y, U, k)
        z, Cz, f = _least_squares(Y, U, k, p_prior, P_prior)
        std = np.sqrt(np.diag(Cz[NX:, NX:]))
        assert np.all(np.abs(est.p_hat - z[NX:]) <= 1e-3 * std), (est.p_hat - z[NX:]) / std
        ratio = np.linalg.eigvals(np.linalg.solve(Cz[NX:, NX:], est.covariance)).real
        assert np.all(np.abs(ratio - 1) <= 1e-2), ratio
        x = z[:NX]
        for j in range(k):
            x = np.array(f(x, U[j], z[NX:])).ravel()
        x_std = np.sqrt(np.diag(est._Pi[:NX, :NX]))
        assert np.all(np.abs(est._jstate[:NX] - x) <= 1e-3 * x_std)


def test_handover_is_continuous():
    """Handing over after K samples and filtering sample K + 1 gives what the window of
    K + 1 would: no jump of the mean or the covariance at the handover."""
    rng = np.random.default_rng(6)
    p_true = P_TRUE + np.array([-0.5, 0.6, 0.3, -0.7]) * DELTA
    Y, U = _data(rng, 12, p_true)
    handed = _joint(mhe_start_samples=11, mhe_cycle_steps=0)
    window = _joint(mhe_start_samples=12, mhe_cycle_steps=0)
    _feed(handed, Y, U, 12)
    _feed(window, Y, U, 12)
    std = window.std
    # (one sample moves p by about std / sqrt(k), 0.3 std here)
    assert np.all(np.abs(handed.p_hat - window.p_hat) <= 0.1 * std), \
        (handed.p_hat - window.p_hat) / std
    ratio = np.linalg.eigvals(np.linalg.solve(window.covariance, handed.covariance)).real
    assert np.all((ratio > 0.9) & (ratio < 1.1)), ratio
    assert not handed._mhe.active and window._mhe.samples == 12


def test_exact_data_recovers_p():
    """Noise-free estimates of the model's own trajectory (the estimator still assumes the
    odometry noise): after the window the error is the prior's pull, far inside the std."""
    rng = np.random.default_rng(7)
    p_true = P_TRUE + np.array([0.5, -0.5, 0.5, 0.5]) * DELTA
    Y, U = _data(rng, 12, p_true, noise=0.0 * PER_COMPONENT)
    est = _joint(mhe_start_samples=12, mhe_cycle_steps=0)
    p_prior, P_prior = est.p_hat.copy(), est.covariance.copy()
    _feed(est, Y, U, 12)
    e = est.p_hat - p_true
    pull = est.covariance @ np.linalg.solve(P_prior, p_prior - p_true)   # P_k P_0^-1 e_0
    assert np.all(np.abs(e - pull) <= 1e-2 * est.std), (e - pull) / est.std
    assert np.all(np.abs(e) <= 0.05 * DELTA)      # the pull: at most a twentieth of the box


def test_projection_and_restart_after_a_detected_change():
    """The estimate stays in the physical set, and a detected change restarts the window."""
    est = _joint(mhe_start_samples=11, mhe_cycle_steps=0)
    rng = np.random.default_rng(8)
    Y, U = _data(rng, 11, P_TRUE)
    _feed(est, Y, U, 11)
    assert not est._mhe.active and np.all(est.p_hat >= est.lower) \
        and np.all(est.p_hat <= est.upper)
    est.reset()
    assert est._mhe.active and est._mhe.samples == 0
    assert NOISE.shape == (4,)


def test_short_start_is_the_map_of_scipy_least_squares():
    """The short start (5 samples, `mhe_cycle_steps` 2, the fast compiled path): after
    each of its samples the estimate and covariance are the batch MAP that scipy finds on
    the same objective, to the few Gauss-Newton evaluations the bound allows (2, 1, 1, 1,
    1: measured p within 3.9e-3, 6.7e-4, 2.7e-3, 1.3e-2, 4.4e-3 std, x within 1e-2 std, the
    covariance's eigenvalue ratios within 1.4, 0.3, 2.4, 2.9, 1.6 %: the covariance is the
    Hessian's at the last iterate, one step from the optimum)."""
    est = _joint(**SHORT)
    assert est.mhe_samples == 5 and est._mhe.direct is not None and est._mhe.cycle_steps == 2
    rng = np.random.default_rng(9)
    p_true = P_TRUE + np.array([0.6, -0.5, 0.4, 0.7]) * DELTA
    Y, U = _data(rng, 6, p_true)
    for k in (1, 2, 3, 4, 5):
        est = _joint(**SHORT)
        p_prior, P_prior = est.p_hat.copy(), est.covariance.copy()
        _feed(est, Y, U, k)
        z, Cz, f = _least_squares(Y, U, k, p_prior, P_prior)
        std = np.sqrt(np.diag(Cz[NX:, NX:]))
        assert np.all(np.abs(est.p_hat - z[NX:]) <= 2e-2 * std), (est.p_hat - z[NX:]) / std
        ratio = np.linalg.eigvals(np.linalg.solve(Cz[NX:, NX:], est.covariance)).real
        assert np.all(np.abs(ratio - 1) <= 5e-2), ratio
        x = z[:NX]
        for j in range(k):
            x = np.array(f(x, U[j], z[NX:])).ravel()
        x_std = np.sqrt(np.diag(est._Pi[:NX, :NX]))
        assert np.all(np.abs(est._jstate[:NX] - x) <= 2e-2 * x_std)
        assert est._mhe.active == (k < 5)


def test_short_start_keeps_its_step_bound():
    """At most max(1, 2 // n) Gauss-Newton evaluations at the window's n-th sample, each
    over the n samples: at most 2, 2, 3, 4, 5 model steps per cycle whatever the data (a large
    initial error: the prior's corner); after the handover the filter alone."""
    rng = np.random.default_rng(10)
    p_true = P_TRUE + np.array([1.0, -1.0, 1.0, 1.0]) * DELTA
    Y, U = _data(rng, 7, p_true)
    est = _joint(**SHORT)
    for n in range(1, 6):
        before = est._mhe.evaluations
        est.update(Y[n - 1], U[n - 1], Y[n])
        assert 1 <= est._mhe.evaluations - before <= max(1, 2 // n)
    before = est._mhe.evaluations
    _feed(est, Y[5:], U[5:], 2)       # after the handover: the filter alone
    assert est._mhe.evaluations == before and not est._mhe.active


def test_short_start_exact_data_recovers_p():
    """Noise-free estimates (the estimator still assumes the odometry noise): the start's
    estimate is scipy's MAP of the same data; after 25 samples (start, then the filter,
    which is not the batch MAP: measured 0.06-0.5 std from the prior's pull P_k P_0^-1
    (p_0 - p)) the error is inside one std per parameter and a twentieth of the box."""
    rng = np.random.default_rng(11)
    p_true = P_TRUE + np.array([0.5, -0.5, 0.5, 0.5]) * DELTA
    Y, U = _data(rng, 25, p_true, noise=0.0 * PER_COMPONENT)
    est = _joint(**SHORT)
    p_prior, P_prior = est.p_hat.copy(), est.covariance.copy()
    _feed(est, Y, U, 5)
    z, Cz, _ = _least_squares(Y, U, 5, p_prior, P_prior)
    std = np.sqrt(np.diag(Cz[NX:, NX:]))
    assert np.all(np.abs(est.p_hat - z[NX:]) <= 2e-2 * std), (est.p_hat - z[NX:]) / std
    _feed(est, Y[5:], U[5:], 20)
    e = est.p_hat - p_true
    assert np.all(np.abs(e) <= est.std), e / est.std
    assert np.all(np.abs(e) <= 0.05 * DELTA)


def test_warm_up_changes_no_estimate(monkeypatch):
    """The construction's warm-up (`_warm_up`: a start's worth of updates on a vehicle at
    rest, then a reset) leaves nothing behind: the same data give bit-identical estimates,
    covariances and tube factors with and without it, through the start, the handover and
    a restart."""
    from flightctl.joint_estimation import JointParameterEstimator

    rng = np.random.default_rng(12)
    p_true = P_TRUE + np.array([0.5, -0.4, 0.3, 0.6]) * DELTA
    Y, U = _data(rng, 12, p_true)
    warm = _joint(**SHORT)
    monkeypatch.setattr(JointParameterEstimator, "_warm_up", lambda self, vehicle: None)
    cold = _joint(**SHORT)
    assert warm._mhe.evaluations == cold._mhe.evaluations == 0
    gated = make_estimator(VEHICLE, DT, DELTA, EstimationConfig(enabled=True, **SHORT),
                           odometry_noise_std=NOISE, outlier_probability=1e-3)
    assert gated.outliers == gated.jumps == 0 and gated._mhe.samples == 0
    for est in (warm, cold):
        est.reset()
    for k in range(12):
        if k == 8:
            warm.reset(), cold.reset()
        for est in (warm, cold):
            est.update(Y[k], U[k], Y[k + 1])
        assert np.array_equal(warm._jstate, cold._jstate)
        assert np.array_equal(warm.param_factor(), cold.param_factor())


def test_start_filter_update_is_the_one_linearisation_filter():
    """During the start the filter's update runs with its `single` input set: the same
    compiled update as the filter with `iterations` 1 (a separate library), to round-off,
    on the same first sample from the prior."""
    rng = np.random.default_rng(13)
    p_true = P_TRUE + np.array([0.8, -0.6, 0.5, 0.9]) * DELTA
    Y, U = _data(rng, 3, p_true)
    start, one = _joint(**SHORT), _joint(mhe_start_samples=0, iterations=1)
    full = _joint(mhe_start_samples=0)
    for k in range(2):
        if k:   # the same state before the second sample too
            one._jstate[:] = full._jstate[:] = start._jstate
            one._last_next = full._last_next = start._last_next
        for est in (start, one, full):
            est.update(Y[k], U[k], Y[k + 1])
        a, b = start._held.state_next, one._held.state_next
        assert np.allclose(a, b, rtol=1e-12, atol=1e-18), np.abs(a - b).max()
        assert not np.allclose(full._held.state_next[:17], a[:17], rtol=1e-6, atol=0)


def test_first_sample_call_is_two_gauss_newton_steps():
    """The first sample's two evaluations in one compiled call (`mhe_gn1x2`) equal two
    calls of the one-step function, the second from the first's iterate (to round-off),
    from a point away from the optimum."""
    rng = np.random.default_rng(14)
    p_true = P_TRUE + np.array([0.9, -0.9, 0.7, 0.9]) * DELTA
    Y, U = _data(rng, 2, p_true)
    est = _joint(**SHORT)
    est.update(Y[0], U[0], Y[1])          # the window holds sample 1
    mhe = est._mhe
    z0 = np.r_[Y[0], est.p_nominal]
    one, two = mhe.direct[0][0], mhe.first_two[0]
    one.z[:] = z0
    one()
    assert one.converged[0] < 0.5
    one.z[:] = one.z_next
    one()
    two.z[:] = z0
    two()
    for name in ("z_next", "x_k", "C", "L"):
        a, b = getattr(one, name), getattr(two, name)
        assert np.allclose(a, b, rtol=1e-10, atol=1e-14 * np.abs(a).max()), name
