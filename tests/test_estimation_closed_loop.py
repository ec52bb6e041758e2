"""Consistency of the parameter estimator in closed loop (issue 13, Sect. 4), judged against
the plant's true p.

test_estimation's and test_joint_estimation's NEES tests feed the filters data from the
controller's own model driven by a stabiliser that knows the true p, open loop, with white
noise of exactly the filter's R (or the odometry noise) added: they check the filters'
algebra. They cannot see what the closed loop does: the in-process sim's real one-step
errors (RK4 against the plant's substeps) are 1e4-1e6 times smaller than `innovation_std`,
the commands depend on the noise, and the first samples are linearised at a p_hat one
prior std away from the truth. Here ST-MPC flies track-B's start transient (the first 0.5
s, where track-B's maximum deviation arises) with dp drawn from the estimator's prior, and
the judge is the plant's p: the mean over the flights of e' P^-1 e (4 dof) against the
two-sided 95 % band chi^2(4 R) / R, and how often p lies outside c P, the untruncated
ellipsoid of W (c the `confidence` quantile of chi^2(4)).

Measured in docs/results/wave3/s10-consistency (README there: 20-flight figures).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from flightctl import make_controller
from flightctl.estimation import make_estimator
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly

SCENARIO = dataclasses.replace(load_scenario("track-B"), duration_s=0.52)   # 26 cycles
NOISE = (0.002, 0.01, 0.001, 0.01)      # POS m, VEL m/s, QUAT, RATE rad/s (sitl --noise)
RUNS = 20
CYCLES = slice(1, 26)                   # after the first sample, up to 0.5 s


def _odometry(rng):
    scale = np.repeat(NOISE, [3, 3, 4, 3])

    def measure(x):
        y = x + rng.normal(0.0, 1.0, 13) * scale
        y[6:10] /= np.linalg.norm(y[6:10])
        return y
    return measure


def _flights(noise: bool, prior_std_factor: float, truncate_std: float, seed: int,
             **settings):
    """(NEES (RUNS, cycles), c of W): RUNS flights with dp ~ the prior N(0, (factor
    Delta p_max)^2), truncated at `truncate_std` prior stds; `settings` more estimation
    settings (`mhe_start_samples=25`)."""
    rng = np.random.default_rng(seed)
    overrides = {"estimation.enabled": True, "estimation.prior_std_factor": prior_std_factor,
                 **{f"estimation.{k}": v for k, v in settings.items()}}
    nees = []
    for i in range(RUNS):
        ctrl = make_controller("st-mpc", SCENARIO, **overrides)
        cc = ctrl.scenario.controller
        std = prior_std_factor * np.array(cc.param_deviation_max)
        while True:
            dp = rng.normal(0.0, std)
            if np.all(np.abs(dp) <= truncate_std * std):
                break
        measure = None
        if noise:
            ctrl.use_estimator(make_estimator(SCENARIO.vehicle, ctrl.period_s,
                                              cc.param_deviation_max, cc.estimation,
                                              odometry_noise_std=NOISE))
            measure = _odometry(np.random.default_rng(seed * 1000 + i))
        p_true = np.array(SCENARIO.vehicle.nominal_params) + dp
        run = []

        def on_cycle(t, x, u, c, run=run, p_true=p_true):
            e = c.estimator.p_hat - p_true
            run.append(float(e @ np.linalg.solve(c.estimator.covariance, e)))

        res = fly(SCENARIO, ctrl, dp=dp, measure=measure, on_cycle=on_cycle)
        assert res.success and res.estimation["jumps"] == 0
        nees.append(run)
    return np.array(nees), ctrl.estimator.confidence_scale


def _band():
    return chi2.ppf([0.025, 0.975], 4 * RUNS) / RUNS


@pytest.mark.slow
def test_exact_estimates_the_filter_is_cautious_and_w_contains_p():
    """The sim's exact state estimates: p lies inside c P in every cycle, and the filter
    is far more cautious than consistent (mean NEES below the band): with innovations
    1e4-1e6 times smaller than R the error is the prior's pull P_k P_0^-1 (p_0 - p), not
    noise, and no constant R is consistent (the README: at the sim's real error the NEES
    is 40-400 in the first cycles and the jump test fires with no change)."""
    nees, c = _flights(noise=False, prior_std_factor=1.0, truncate_std=1.0, seed=1)
    lo, _ = _band()
    assert np.all(nees[:, CYCLES] <= c)
    assert nees[:, CYCLES].mean() < 0.05 * lo


@pytest.mark.slow
def test_noisy_estimates_consistent_when_the_initial_error_is_small():
    """With odometry noise (the joint filter) and a prior a quarter of the box (dp drawn
    from it, to 3 std), the mean NEES of the start transient is inside its two-sided band
    and p lies outside c P in about 1 - confidence of the cycles."""
    nees, c = _flights(noise=True, prior_std_factor=0.25, truncate_std=3.0, seed=2)
    lo, hi = _band()
    assert lo <= nees[:, CYCLES].mean() <= hi, nees[:, CYCLES].mean(axis=0)
    assert np.mean(nees[:, CYCLES] > c) <= 0.03


@pytest.mark.slow
def test_noisy_estimates_consistent_with_the_full_prior():
    """The same with the prior of the box (dp drawn from it, truncated to the box) and the
    short moving-horizon start (its first 5 samples, at most max(1, 2 // n) Gauss-Newton
    evaluations at its n-th).
    The recursive filter alone is overconfident here (docs/results/wave3/s10-consistency:
    mean NEES 5.25, p outside c P in 6.2 % of these cycles, 13 % with the README's noise
    seeds): its first samples stay linearised up to one prior std from the true p. The
    window's batch MAP over 25 samples measured 3.77 and 1.6 % (docs/results/wave3/s10-mhe);
    the short start's 3.89 and 1.8 % (docs/results/wave3/s11-start/test_flights_probe.txt:
    with 3 samples 4.39 and 4.6 %, one flight outside in 19 of its 25 cycles)."""
    nees, c = _flights(noise=True, prior_std_factor=1.0, truncate_std=1.0, seed=1,
                       mhe_start_samples=5, mhe_cycle_steps=2)
    lo, hi = _band()
    assert lo <= nees[:, CYCLES].mean() <= hi, nees[:, CYCLES].mean(axis=0)
    assert np.mean(nees[:, CYCLES] > c) <= 0.03
