"""Fly st-mpc (every tube_gains x remark3), st-mpc-lqr, zoro, mpc and the KKT-LU route on
track-A and the aperture, nominal and with a dp; save x, u, rho_u to an npz:
    PYTHONPATH=TREE python docs/results/tube_gains_bench/equivalence_flights.py OUT.npz
(TREE: this repository, or a copy of main at db00064), then equivalence_compare.py."""
import sys

import numpy as np

from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

SETTINGS = ("paper", "infinite-tail", "receding")
cases = [("st-mpc", {"tube_gains": tg, "remark3": r3}) for tg in SETTINGS
         for r3 in ("all-stages", "own-stage")]
cases += [("st-mpc-lqr", {"tube_gains": tg}) for tg in SETTINGS]
cases += [("zoro", {}), ("mpc", {}), ("st-mpc", {"gains": "kkt-lu"})]
out = {}
for scen in ("track-A", "aperture"):
    sc = load_scenario(scen)
    dpm = np.array(sc.controller.param_deviation_max)
    scale = 0.8 if scen == "track-A" else 0.25
    for dpname, dp in (("nominal", None), ("dp", scale * dpm * np.array([1, -1, 1, 1]))):
        for kind, o in cases:
            if "gains" in o and (scen != "track-A" or dp is not None):
                continue
            key = f"{scen}|{dpname}|{kind}|" + ",".join(f"{k}={v}" for k, v in o.items())
            r = fly(sc, make_controller(kind, sc, **o), dp=dp, log_tubes=True)
            out[key + "|x"], out[key + "|u"], out[key + "|rho"] = r.x, r.u, r.rho_u
            print(key, r.success, r.failure_reason, len(r.t), flush=True)
np.savez(sys.argv[1], **out)
