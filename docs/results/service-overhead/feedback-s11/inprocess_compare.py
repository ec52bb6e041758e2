"""One scenario flown in-process (sitl.closed_loop.fly, ST-MPC) without and with
qp.affine_feedback in this tree: r, u, x differences and the map's counters.

    [EPS=1e-11] python docs/results/service-overhead/feedback-s11/inprocess_compare.py SCENARIO

EPS sets qp.eps_abs on both sides (ProxQP's tolerance: the default 1e-8 is what the
differences at the default settings come from).
"""

import os
import sys
import time

import numpy as np

from flightctl import load_scenario, make_controller
from flightctl.config import replace_path
from sitl.closed_loop import fly

name = sys.argv[1]
out = {}
for on in (False, True):
    sc = load_scenario(name)
    if os.environ.get("EPS"):
        sc = sc.with_controller(replace_path(sc.controller, "qp.eps_abs", float(os.environ["EPS"])))
    sc = sc.with_controller(replace_path(sc.controller, "qp.affine_feedback", on))
    c = make_controller("st-mpc", sc)
    t0 = time.perf_counter()
    out[on] = fly(sc, c)
    a = c.rti.affine
    print(f"affine_feedback {on}: {time.perf_counter() - t0:.1f} s, success {out[on].success}",
          a and {k: getattr(a, k) for k in ("prepared", "guessed", "stepped", "unprepared",
                                            "accepted", "rejected_primal", "rejected_dual")})
for f in ("r", "u", "x"):
    print(f, "max diff", np.abs(np.asarray(getattr(out[False], f))
                                - np.asarray(getattr(out[True], f))).max())
