"""Tried and rejected: damp the tubes between cycles, rho_k = max(rho_new, lam * rho_{k-1}
shifted by a stage, rho_0 = 0) (conservative, so E_p containment would hold), patched on
`flightctl.controllers.cap_radii` in this process only.

python docs/results/estimation/heavy-aperture-st-mpc/damp_tried.py > damp_tried.txt
"""

import numpy as np

import flightctl.controllers as controllers
from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

POINTS = {"g0185": [0, -0.02, -0.01, 0.1], "g0191": [0, -0.02, 0, 0.1],
          "g0437": [0.02, 0.02, -0.01, 0.1], "g0365": [0.02, -0.02, -0.01, 0.1]}
ORIGINAL = controllers.cap_radii


def run(sc, qv, dp, lam, estimate) -> str:
    prev = [None]

    def damped(rho, cap):
        if prev[0] is not None and lam > 0:
            shifted = np.vstack([prev[0][1:], prev[0][-1:]])
            shifted[0] = 0.0
            rho = np.maximum(rho, lam * shifted)
        out = ORIGINAL(rho, cap)
        prev[0] = out[0].copy()
        return out

    controllers.cap_radii = damped
    try:
        c = make_controller("st-mpc", sc, **{"estimation.enabled": estimate,
                                             "weights.velocity": qv})
        r = fly(sc, c, dp=dp)
    finally:
        controllers.cap_radii = ORIGINAL
    outcome = f"pass {r.t_pass:.2f}" if r.success else "FAIL"
    return f"{outcome} rs={c.diagnostics.relaxed_solves}"


def main() -> None:
    sc = load_scenario("aperture")
    for qv in (0.02, 0.05):
        for estimate in (True, False):
            for lam in (0.0, 0.8, 0.95):
                cells = [f"{n} {run(sc, qv, dp, lam, estimate)}" for n, dp in POINTS.items()]
                print(qv, estimate, lam, " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
