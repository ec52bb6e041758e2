"""Diagnostic: is the noisy transient's overconfidence the adaptive feedback (the controller
flying p_hat and sizing its tubes by W) or the filter on the data? The test's full-prior
flights (tests/test_estimation_closed_loop.py, same seeds) with the estimator as an observer
only: `Controller._apply_estimate` and `_model_params` replaced so that the controller is
the non-adaptive ST-MPC (nominal p, its hover input, the prior-box W_0) while the filter
runs beside it on the same samples.

    PYTHONPATH=<tree>:<tree>/tests python observer_only_probe.py
"""

import numpy as np
from test_estimation_closed_loop import CYCLES, _band, _flights

from flightctl.controllers import Controller

lo, hi = _band()
print(f"band [{lo:.2f}, {hi:.2f}]")
for label in ("adaptive (the estimate used)", "observer only"):
    if label == "observer only":
        def _apply_estimate(self):
            self.param_factor = np.diag(self.scenario.controller.param_deviation_max)

        def _model_params(self):
            delta = np.array(self.scenario.controller.param_deviation_max)
            return np.array(self.scenario.vehicle.nominal_params), np.diag(delta**2)

        Controller._apply_estimate = _apply_estimate
        Controller._model_params = _model_params
    nees, c = _flights(noise=True, prior_std_factor=1.0, truncate_std=1.0, seed=1)
    w = nees[:, CYCLES]
    print(f"{label}: mean NEES 1..25 {w.mean():.3f}, outside c P {np.mean(w > c):.3f}, "
          f"per flight {np.round(w.mean(axis=1), 1).tolist()}", flush=True)
