"""Fly one controller's nominal run and a list of grid points, print one JSON line each.

    PYTHONPATH=<tree> python ab_subset.py SCENARIO KIND POINTS.json '{"setting": value}'

POINTS.json: [[run, gx, gy, gz, mp], ...]. The deviation is against this controller's own
nominal flight (dp = 0, the same settings), as the campaign's (flightctl.campaign.tasks).
The estimate's NEES (mean over 25-cycle windows from cycles 1, 25, 100, 300) is added.
"""

import json
import sys

import numpy as np

from flightctl.campaign.tasks import deviation
from flightctl.controllers import make_controller
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly


def nees(result):
    if not result.estimation:
        return None
    series = result.estimation["series"]
    z = (np.array(series["p_error"]) / np.array(series["p_std"])) ** 2
    return [round(float(np.mean(z[k:k + 25].sum(axis=1))), 4) for k in (1, 25, 100, 300)]


def main():
    scenario_name, kind = sys.argv[1], sys.argv[2]
    points = json.load(open(sys.argv[3]))
    overrides = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
    scenario = load_scenario(scenario_name)

    def one(dp):
        return fly(scenario, make_controller(kind, scenario, **overrides),
                   dp=np.array(dp, dtype=float))

    nominal = one([0.0, 0.0, 0.0, 0.0])
    for run, *dp in points:
        res = one(dp)
        e = deviation(res.r, nominal.r)
        k = int(np.argmax(e))
        print(json.dumps(dict(
            run=run, kind=kind, settings=overrides, dp=dp, success=bool(res.success),
            failure=res.failure_reason, t_pass=res.t_pass,
            max_deviation_m=float(e[k]), t_max_s=float(res.t[k]),
            rmse_deviation_m=float(np.sqrt(np.mean(e**2))),
            jumps=(res.estimation or {}).get("jumps"), nees=nees(res))), flush=True)


if __name__ == "__main__":
    main()
