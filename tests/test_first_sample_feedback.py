"""`estimation.first_sample_feedback` and `estimation.exact_sample_noise` (docs/results/wave3/
s12-trackB): the first sample taken in cycle 1's feedback phase, and R at the model's own
one-step error for exact samples.

The judges are a second estimator fed the controller's own chain of (x_k, u_k, x_{k+1})
(not the controller's bookkeeping), the QP an `off` controller prepares from the same
history, and the configuration's own numbers.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flightctl import make_controller
from flightctl.estimation import make_estimator
from flightctl.model import hover_state
from flightctl.scenario import load_scenario
from sitl.plant import Plant

SCENARIO = dataclasses.replace(load_scenario("track-B"), duration_s=0.2)
DP = np.array([0.04, 0.04, 0.02, 0.1])   # g0449, track-B's worst grid point


def _cycles(mode: str, cycles: int, **settings):
    """Fly `cycles` cycles of adaptive ST-MPC on the plant with dp = DP; returns the
    controller, the states x_0..x_cycles, the commands u_0..u_{cycles-1} and, per cycle, the
    prediction model's p and the input tightening of the QP the feedback solved."""
    ctrl = make_controller("st-mpc", SCENARIO, **{
        "estimation.enabled": True, "estimation.first_sample_feedback": mode,
        **{f"estimation.{k}": v for k, v in settings.items()}})
    x0 = hover_state(SCENARIO.start)
    plant = Plant(SCENARIO.vehicle, ctrl.period_s, x0, DP)
    xs, us, solved_p, solved_rho = [x0], [], [], []
    ctrl.initialize(x0, 0.0)
    for k in range(cycles):
        u = ctrl.feedback(xs[-1], k * ctrl.period_s)
        solved_p.append(ctrl.rti.linearisation.p_in[0].copy())
        solved_rho.append(ctrl.rti.prepared.rho_u.copy())
        ctrl.prepare()
        us.append(u)
        xs.append(plant.step(u).x)
    return ctrl, xs, us, solved_p, solved_rho


def _reference_estimator(ctrl, xs, us, samples: int):
    """A fresh estimator of the same configuration fed the first `samples` samples."""
    cc = ctrl.scenario.controller
    est = make_estimator(ctrl.scenario.vehicle, ctrl.period_s, cc.param_deviation_max,
                         cc.estimation)
    for k in range(samples):
        est.update(xs[k], us[k], xs[k + 1])
    return est


def test_model_mode_solves_cycle_1_at_the_first_samples_estimate():
    ctrl, xs, us, solved_p, solved_rho = _cycles("model", 4)
    nominal = np.array(SCENARIO.vehicle.nominal_params)
    np.testing.assert_array_equal(solved_p[0], nominal)     # cycle 0: no sample can exist
    after_one = _reference_estimator(ctrl, xs, us, 1)
    # the QP of cycle 1 is linearised at the estimate of the sample (x_0, u_0, x_1) ...
    np.testing.assert_allclose(solved_p[1], after_one.p_hat, rtol=0, atol=1e-12)
    assert solved_p[1][3] > nominal[3] + 0.05     # ... which has seen the heavier vehicle
    # no sample is used twice or lost: after 4 cycles, the 3 samples up to x_3
    after_all = _reference_estimator(ctrl, xs, us, 3)
    np.testing.assert_allclose(ctrl.estimator.p_hat, after_all.p_hat, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ctrl.estimator.covariance, after_all.covariance,
                               rtol=1e-9, atol=0)
    # against the QP the default (`off`) prepares from the same history (QP 0 and u_0 are
    # the same): cycle 1's tubes are the prior box's there, smaller here
    off, xs_off, us_off, p_off, rho_off = _cycles("off", 2)
    np.testing.assert_allclose(us_off[0], us[0], rtol=0, atol=1e-12)   # round-off only
    np.testing.assert_array_equal(p_off[1], nominal)
    assert rho_off[1].max() > 0
    assert np.all(solved_rho[1] <= rho_off[1] + 1e-12)
    assert solved_rho[1].sum() < 0.5 * rho_off[1].sum()


def test_weight_mode_keeps_the_model_and_shrinks_the_tubes():
    ctrl, xs, us, solved_p, solved_rho = _cycles("weight", 2)
    np.testing.assert_array_equal(solved_p[1], np.array(SCENARIO.vehicle.nominal_params))
    off = _cycles("off", 2)[4]
    assert solved_rho[1].sum() < 0.5 * off[1].sum()


def test_a_loop_that_reports_its_samples_times_keeps_the_sample_without_its_time():
    """A loop that tells the controller its samples' times (`observed`, on the estimates'
    clock) but does not give the feedback that time: cycle 1's QP stays as prepared (the
    service gives it, `measured_s`: test_service_estimation.py)."""
    ctrl = make_controller("st-mpc", SCENARIO, **{
        "estimation.enabled": True, "estimation.first_sample_feedback": "model"})
    x0 = hover_state(SCENARIO.start)
    plant = Plant(SCENARIO.vehicle, ctrl.period_s, x0, DP)
    ctrl.initialize(x0, 0.0)
    u = ctrl.feedback(x0, 0.0)
    ctrl.observed(0.0, u, 0.0)
    ctrl.prepare()
    x1 = plant.step(u).x
    ctrl.feedback(x1, ctrl.period_s)
    np.testing.assert_array_equal(ctrl.rti.linearisation.p_in[0],
                                  np.array(SCENARIO.vehicle.nominal_params))


@pytest.mark.parametrize("exact", [True, False])
def test_exact_sample_noise_is_the_model_error_only_for_exact_samples(exact):
    sc = load_scenario("track-B")
    ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True,
                                            "estimation.exact_sample_noise": "model_error_std"})
    cc = ctrl.scenario.controller
    est = make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max, cc.estimation,
                         exact_samples=exact)
    # the documented defaults (flightctl/config.py), typed here: r, v, q, w per component
    model_error = np.repeat([1e-7, 3e-6, 5e-8, 2e-7], [3, 3, 4, 3])
    innovation = np.repeat([1e-4, 2e-3, 1e-4, 1e-2], [3, 3, 4, 3])
    expected = model_error if exact else innovation
    np.testing.assert_allclose(est.inv_noise, 1.0 / expected**2, rtol=1e-12)
    # the in-process controller's own estimator is built with exact samples
    np.testing.assert_allclose(ctrl.estimator.inv_noise, 1.0 / model_error**2, rtol=1e-12)
