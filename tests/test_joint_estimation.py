"""The joint filter on (x, p) for noisy state estimates, judged against the true p and x.

The data come from the controller's own discrete model with the true p, driven by the
attitude stabiliser of test_estimation (it sees the true state); the filters see every
state estimate with additive white noise, as the service's odometry has.
"""

import numpy as np
import pytest
from scipy.stats import chi2
from test_estimation import DELTA, DT, P_TRUE, VEHICLE, _rocking, _stabiliser

from flightctl.config import EstimationConfig
from flightctl.estimation import OneStepModel, ParameterEstimator, make_estimator
from flightctl.joint_estimation import JointParameterEstimator
from flightctl.model import hover_state

NOISE = np.array([0.002, 0.01, 0.001, 0.01])      # r m, v m/s, q, w rad/s (sitl --noise)
PER_COMPONENT = np.repeat(NOISE, [3, 3, 4, 3])


def _joint(**settings) -> JointParameterEstimator:
    cfg = EstimationConfig(enabled=True, **settings)
    est = make_estimator(VEHICLE, DT, DELTA, cfg, odometry_noise_std=NOISE)
    assert isinstance(est, JointParameterEstimator)
    return est


def _fly_noisy(estimators, p_of_k, steps, rng, record=None, noise=PER_COMPONENT):
    """Feed every estimator the same noisy state estimates y_k = x_k + n_k."""
    plant = OneStepModel(VEHICLE, DT)
    x = hover_state([0.0, 0.0, 1.0])
    y = x + noise * rng.normal(size=13)
    for k in range(steps):
        p = p_of_k(k)
        u = _stabiliser(x, p, rng, tilt_rad=_rocking(k))
        plant(x, u, p)
        x = plant.x_next.copy()
        y_next = x + noise * rng.normal(size=13)
        results = [est.update(y, u, y_next) for est in estimators]
        if record is not None:
            record(k, p, results)
        y = y_next


def test_without_noise_the_estimator_is_the_filter_on_p():
    cfg = EstimationConfig(enabled=True)
    assert type(make_estimator(VEHICLE, DT, DELTA, cfg)) is ParameterEstimator
    assert type(make_estimator(VEHICLE, DT, DELTA, cfg, (0, 0, 0, 0))) is ParameterEstimator


def test_nees_within_chi2_bounds_with_noise_on_every_state_estimate():
    """The joint filter is consistent where the filter on p alone is not: the innovations
    of noisy state estimates are correlated from one sample to the next, and the noise
    enters the sensitivity M (docs/results/estimation/noise_consistency.md)."""
    rng = np.random.default_rng(21)
    runs, steps = 20, 60
    nees = np.zeros((2, runs, steps))
    for r in range(runs):
        p = P_TRUE + np.clip(rng.normal(size=4) * DELTA, -DELTA, DELTA) * 0.5
        joint = _joint(random_walk=(0.0, 0.0, 0.0, 0.0))
        alone = ParameterEstimator(VEHICLE, DT, DELTA, joint.config, odometry_noise_std=NOISE)

        def record(k, p_true, _results, r=r, filters=(joint, alone)):
            for i, est in enumerate(filters):
                e = est.p_hat - p_true
                nees[i, r, k] = e @ np.linalg.solve(est.covariance, e)

        _fly_noisy([joint, alone], lambda k, p=p: p, steps, rng, record)
        assert joint.jumps == 0
    lo, hi = chi2.ppf([0.025, 0.975], 4 * runs) / runs
    mean = nees.mean(axis=1)                            # per filter and step
    assert lo <= mean[0].mean() <= hi, mean[0]
    assert np.mean((mean[0] >= lo) & (mean[0] <= hi)) >= 0.85, mean[0]
    assert not lo <= mean[1].mean() <= hi               # the filter on p alone is not


def test_payload_change_detected_and_reconverged_with_noise():
    est = _joint()
    change, p_after = 100, P_TRUE + np.array([0.0, 0.0, 0.0, -0.1])   # a 0.1 kg drop
    fired, errors = [], []

    def record(k, p, results):
        if results[0].jump_detected:
            fired.append(k)
        errors.append(est.p_hat - p)

    _fly_noisy([est], lambda k: P_TRUE if k < change else p_after, 200,
               np.random.default_rng(22), record)
    errors = np.abs(np.array(errors))
    assert fired and change <= fired[0] <= change + 5 and len(fired) == 1, fired
    settled = change + 25                                  # 0.5 s after the change
    assert np.all(errors[settled:, 3] <= 0.02) and np.all(errors[settled:, :2] <= 0.005)
    assert np.all(errors[change - 20:change, 3] <= 0.02)   # converged before it too


def test_a_broken_chain_starts_from_the_measurement():
    """A sample whose start is not the last sample's end (a pause): x_k is the new
    measurement, with the odometry's covariance and no correlation with p, as in a new
    filter holding the same estimate of p (the filter's rule: no moving-horizon start)."""
    rng = np.random.default_rng(23)
    est = _joint(mhe_start_samples=0)
    _fly_noisy([est], lambda k: P_TRUE, 30, rng)
    fresh = _joint(mhe_start_samples=0)
    fresh.reset(est.p_hat)
    fresh.covariance = est.covariance
    x = hover_state([0.1, 0.0, 1.0]) + PER_COMPONENT * rng.normal(size=13)
    u = _stabiliser(x, P_TRUE, rng)
    plant = OneStepModel(VEHICLE, DT)
    plant(x, u, P_TRUE)
    for f in (est, fresh):
        f.update(x, u, plant.x_next.copy())
    np.testing.assert_allclose(est.p_hat, fresh.p_hat, rtol=0, atol=1e-15)
    np.testing.assert_allclose(est.covariance, fresh.covariance, rtol=1e-12, atol=1e-20)


def test_joint_filter_without_noise_on_some_blocks():
    noise = (0.002, 0.01, 0.0, 0.0)          # exact attitude and rates: C_xx singular there
    est = make_estimator(VEHICLE, DT, DELTA,
                         EstimationConfig(enabled=True, mhe_start_samples=5),
                         odometry_noise_std=noise)
    rng = np.random.default_rng(24)
    assert est.mhe_samples == 0      # the moving-horizon start needs noise on every block
    _fly_noisy([est], lambda k: P_TRUE, 60, rng, noise=np.repeat(noise, [3, 3, 4, 3]))
    assert np.all(np.isfinite(est.p_hat)) and np.all(np.isfinite(est.covariance))
    assert np.abs(est.p_hat - P_TRUE)[[0, 1, 3]] == pytest.approx(0, abs=0.01)
