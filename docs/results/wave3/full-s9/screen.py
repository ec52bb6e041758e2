"""The candidate screening of candidates.jsonl (one JSON line per point):

    PYTHONPATH=<tree> python screen.py track-B KIND '[[gx, gy, gz, mp], ...]' '{"k": v}'

Flies KIND's nominal flight and each dp with the settings; prints the maximum deviation
against that nominal, its time, the RMSE, jumps detected and the estimate's NEES (mean over
25-cycle windows from cycles 1, 25, 100, 300). The runs of candidates.jsonl came from this
script as /tmp/s9/var.py (same code), flown from d8cd9ca (initial_tube_iterations rows:
b8a8880, the same defaults).
"""

import json
import sys

import numpy as np

from flightctl.campaign.tasks import deviation
from flightctl.controllers import make_controller
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly


def nees(r):
    if not r.estimation:
        return None
    series = r.estimation["series"]
    z = (np.array(series["p_error"]) / np.array(series["p_std"])) ** 2
    return [round(float(np.mean(z[k:k + 25].sum(axis=1))), 3) for k in (1, 25, 100, 300)]


def main():
    sc_name, kind = sys.argv[1], sys.argv[2]
    dps = json.loads(sys.argv[3])
    ov = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
    sc = load_scenario(sc_name)

    def one(d):
        return fly(sc, make_controller(kind, sc, **ov), dp=np.array(d, float))

    nom = one([0, 0, 0, 0])
    for d in dps:
        r = one(d)
        e = deviation(r.r, nom.r)
        k = int(np.argmax(e))
        print(json.dumps(dict(kind=kind, ov=ov, dp=d, max=round(float(e[k]), 5),
                              t=round(float(r.t[k]), 2),
                              rmse=round(float(np.sqrt(np.mean(e**2))), 5), ok=r.success,
                              jumps=(r.estimation or {}).get("jumps"), nees_end=nees(r))),
              flush=True)


if __name__ == "__main__":
    main()
