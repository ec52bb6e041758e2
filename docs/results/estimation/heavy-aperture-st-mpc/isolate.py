"""Which part of adaptive ST-MPC makes the heavy aperture points fail: each variant changes
one thing (by patching the controller object of this process, nothing in the package).

python docs/results/estimation/heavy-aperture-st-mpc/isolate.py
"""

from __future__ import annotations

import numpy as np

from flightctl import load_scenario, make_controller
from flightctl.estimation import hover_input
from sitl.closed_loop import fly

POINTS = {"g0185": [0.0, -0.02, -0.01, 0.1], "g0191": [0.0, -0.02, 0.0, 0.1],
          "g0437": [0.02, 0.02, -0.01, 0.1]}


def w_fixed_at_prior(c, dp):
    """the model follows p_hat, the tubes keep W_0 = diag(Delta p_max^2)"""
    apply, L0 = c._apply_estimate, np.diag(np.array(c.scenario.controller.param_deviation_max))

    def patched():
        apply()
        c.param_factor = L0.copy()
    c._apply_estimate = patched
    patched()


def model_nominal(c, dp):
    """the tubes follow the estimate's W, the model stays at the nominal p"""
    apply, nominal = c._apply_estimate, np.array(c.scenario.vehicle.nominal_params)

    def patched():
        apply()
        c.rti.linearisation.p_in[:] = nominal
        c.rti.cost.u_ref[:] = hover_input(c.scenario.vehicle, nominal[3])
    c._apply_estimate = patched
    patched()


def uref_nominal(c, dp):
    """as today, but the cost's hover feed-forward stays at the nominal m_p"""
    apply, nominal = c._apply_estimate, np.array(c.scenario.vehicle.nominal_params)

    def patched():
        apply()
        c.rti.cost.u_ref[:] = hover_input(c.scenario.vehicle, nominal[3])
    c._apply_estimate = patched
    patched()


def start_at_truth(c, dp):
    """the estimator starts at the true p (prior covariance): no model jump, W shrinks"""
    c.estimator.reset(np.array(c.scenario.vehicle.nominal_params) + np.array(dp))
    c.use_estimator(c.estimator)


def known_heavy(c, dp):
    """the true (heavy) model from t = 0, prior W, no learning: non-adaptive ST-MPC that
    knows p"""
    start_at_truth(c, dp)
    c.estimator.update = lambda *args, **kwargs: None


VARIANTS = [
    ("ST-MPC, no estimation", False, {}, None),
    ("adaptive ST-MPC (today)", True, {}, None),
    ("  W fixed at the prior W_0", True, {}, w_fixed_at_prior),
    ("  model nominal, W shrinks", True, {}, model_nominal),
    ("  hover feed-forward nominal", True, {}, uref_nominal),
    ("  estimator started at the true p", True, {}, start_at_truth),
    ("  true heavy p from t = 0, W_0, no learning", True, {}, known_heavy),
    ("  initial_tube_iterations 0", True, {"initial_tube_iterations": 0}, None),
    ("  remark3 all-stages", True, {"remark3": "all-stages"}, None),
    ("  tube_gains paper", True, {"tube_gains": "paper"}, None),
    ("  model_change_iterations 1", True, {"estimation.model_change_iterations": 1}, None),
    ("  model_change_iterations 2", True, {"estimation.model_change_iterations": 2}, None),
    ("  model_change_iterations 2, threshold 0.5", True,
     {"estimation.model_change_iterations": 2, "estimation.model_change_threshold": 0.5}, None),
]


def main() -> None:
    sc = load_scenario("aperture")
    print("| variant | " + " | ".join(POINTS) + " |")
    print("|---|" + "---|" * len(POINTS))
    for name, est, settings, patch in VARIANTS:
        cells = []
        for dp in POINTS.values():
            c = make_controller("st-mpc", sc, **{"estimation.enabled": est, **settings})
            if patch is not None:
                patch(c, dp)
            r = fly(sc, c, dp=dp)
            z02 = r.x[10, 2]
            outcome = f"pass t_p {r.t_pass:.2f}" if r.success else "FAIL"
            cells.append(f"{outcome}, sat {r.saturated_fraction:.2f}, relaxed "
                         f"{c.diagnostics.relaxed_solves}, z(0.2 s) {z02:.3f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
