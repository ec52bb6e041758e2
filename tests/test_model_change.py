"""Adaptive ST-MPC after a model change (`estimation.model_change_iterations`).

Judged by the plant, not by the controller: the aperture flight is a success when the
simulated vehicle's true state passes the gap (`sitl.closed_loop.fly`), and the tube weight
is checked against the prior box E_p of (12). The point is the one the full-grid Table VI
campaign at N = 25, Q_v = 0.02 with estimation failed (g0185: the heaviest payload, outside
E_p; docs/results/estimation/heavy-aperture-st-mpc).
"""

import numpy as np

from flightctl import make_controller
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly

APERTURE = load_scenario("aperture")
DELTA = np.array(APERTURE.controller.param_deviation_max)
HEAVY = [0.0, -0.02, -0.01, 0.1]     # g0185
# the estimator the setting was built for (the defaults): the first sample waits for
# cycle 1's preparation, R is innovation_std. With the opt-in pair FIRST_SAMPLE the first
# sample is taken in cycle 1's feedback with R at the model's error, and the model then
# moves by less than the threshold in every preparation (docs/results/wave3/s12-trackB)
BEFORE = {"estimation.first_sample_feedback": "off", "estimation.exact_sample_noise":
          "innovation_std"}
FIRST_SAMPLE = {"estimation.first_sample_feedback": "model",
                "estimation.exact_sample_noise": "model_error_std"}


def _flight(dp, estimate=True, **settings):
    ctrl = make_controller("st-mpc", APERTURE, **{"estimation.enabled": estimate, **settings})
    return ctrl, fly(APERTURE, ctrl, dp=dp)


def test_heavy_payload_passes_the_aperture_with_model_change_iterations():
    ctrl, res = _flight(HEAVY, **BEFORE, **{"estimation.model_change_iterations": 2})
    assert res.success, res.failure_reason
    # the climb: the gap (centre 2.4 m, half height 0.1 m) is reached inside it
    ap = APERTURE.aperture
    in_gap = (res.r[:, 0] >= ap.x_range[0]) & (res.r[:, 0] <= ap.x_range[1])
    assert in_gap.any()
    assert np.all(np.abs(res.r[in_gap, 2] - ap.center_z) <= ap.half_height)
    # only the estimate's first updates move the model that much
    assert 1 <= ctrl.diagnostics.model_changes <= 3, ctrl.diagnostics.model_changes
    # the tubes still use the estimator's W, inside the prior ellipsoid E_p
    W = np.array(res.estimation["series"]["param_weight"])
    scaled = np.einsum("ij,kjl,lm->kim", np.diag(1 / DELTA), W, np.diag(1 / DELTA))
    assert np.all(np.linalg.eigvalsh(scaled) <= 1 + 1e-9)
    assert np.allclose(ctrl.prediction.param_weight,
                       ctrl.estimator.param_factor() @ ctrl.estimator.param_factor().T)


def test_model_change_iterations_need_a_moving_model():
    """Without estimation the model never moves: the setting changes nothing; with it at
    its default (0) the adaptive flight is the one flown before the setting existed."""
    plain_ctrl, plain = _flight(HEAVY, estimate=False)
    set_ctrl, with_setting = _flight(HEAVY, estimate=False,
                                     **{"estimation.model_change_iterations": 2})
    assert set_ctrl.diagnostics.model_changes == 0
    np.testing.assert_allclose(with_setting.x, plain.x, rtol=0, atol=1e-9)
    default_ctrl, default = _flight(HEAVY, **BEFORE)
    zero_ctrl, zero = _flight(HEAVY, **BEFORE, **{"estimation.model_change_iterations": 0})
    assert default_ctrl.diagnostics.model_changes == zero_ctrl.diagnostics.model_changes == 0
    np.testing.assert_allclose(zero.x, default.x, rtol=0, atol=1e-9)


def test_heavy_payload_passes_the_aperture_with_the_first_sample_in_cycle_1():
    """FIRST_SAMPLE (first_sample_feedback model, R at the model's error) passes the same
    point without model_change_iterations, where the defaults (BEFORE) hit the wall
    (docs/results/estimation/heavy-aperture-st-mpc): the model's big move is absorbed in
    cycle 1's feedback, and no preparation moves it past the threshold afterwards."""
    ctrl, res = _flight(HEAVY, **FIRST_SAMPLE)
    assert res.success, res.failure_reason
    ap = APERTURE.aperture
    in_gap = (res.r[:, 0] >= ap.x_range[0]) & (res.r[:, 0] <= ap.x_range[1])
    assert in_gap.any()
    assert np.all(np.abs(res.r[in_gap, 2] - ap.center_z) <= ap.half_height)
    # the contrast as measured there (index-aligned tubes, the default); with the opt-in
    # time-aligned tubes this point passes with BEFORE too (docs/results/envelope/
    # s13-aperture-low)
    _, before = _flight(HEAVY, **BEFORE, tube_alignment="index")
    assert not before.success and before.failure_reason == "aperture_violation"
