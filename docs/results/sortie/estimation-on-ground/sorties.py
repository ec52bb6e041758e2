"""Whole sorties from the ground with in-flight estimation (`sim --ground-start --estimate`),
per dp: success, QP failures, touchdown and the final estimate's error against the plant's
true p. Run with PYTHONPATH at the tree to measure:
    python sorties.py LABEL >> sorties.jsonl"""
import json
import sys

import numpy as np

from flightctl import load_scenario, make_controller
from sitl.sortie import fly_sortie

DPS = [(0, 0, 0, 0), (0.02, -0.02, 0, 0.05), (0.03, -0.02, 0.01, 0.1), (0.04, 0.04, 0.02, 0.1),
       (-0.04, 0.04, -0.02, -0.1), (0.04, -0.04, 0.02, -0.1), (-0.04, -0.04, 0.0, 0.1)]
for scenario in ("track-A", "track-B"):
    sc = load_scenario(scenario)
    for controller in ("st-mpc", "mpc"):
        for dp in DPS:
            ctrl = make_controller(controller, sc, **{"estimation.enabled": True})
            r = fly_sortie(sc, ctrl, dp=np.array(dp, float))
            err = ctrl.estimator.p_hat - (np.array(sc.vehicle.nominal_params) + dp)
            td = r.touchdown or {}
            print(json.dumps({"label": sys.argv[1], "scenario": scenario, "controller": controller,
                              "dp": dp, "success": r.success, "failure": r.failure_reason,
                              "qp_failures": r.solver_failures,
                              "touchdown_down_m_s": td.get("vertical_speed_m_s"),
                              "touchdown_tilt_deg": td.get("tilt_deg"),
                              "p_error": [round(float(e), 5) for e in err]}), flush=True)
