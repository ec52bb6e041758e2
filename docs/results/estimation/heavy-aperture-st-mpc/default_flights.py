"""Default flights (no new setting) for the A/B against the branch point: writes the true
states of each flight to OUT.npz. Run once with this tree and once with the branch point's
tree on PYTHONPATH, then compare with --compare A.npz B.npz.

python docs/results/estimation/heavy-aperture-st-mpc/default_flights.py OUT.npz
python docs/results/estimation/heavy-aperture-st-mpc/default_flights.py --compare A.npz B.npz
"""

from __future__ import annotations

import sys

import numpy as np

FLIGHTS = [(scenario, kind, est, dp)
           for scenario, dps in (("aperture", ([0.0, -0.02, -0.01, 0.1], [0.02, 0.02, -0.01, 0.1],
                                               [-0.02, 0.01, 0.01, -0.06])),
                                 ("track-A", ([0.03, -0.03, 0.015, 0.08],)))
           for dp in dps for kind in ("mpc", "st-mpc", "st-mpc-lqr", "zoro")
           for est in (False, True)]


def fly_all(out: str) -> None:
    from flightctl import load_scenario, make_controller
    from sitl.closed_loop import fly
    states = {}
    for scenario, kind, est, dp in FLIGHTS:
        sc = load_scenario(scenario)
        ctrl = make_controller(kind, sc, **{"estimation.enabled": est})
        res = fly(sc, ctrl, dp=dp)
        states[f"{scenario}|{kind}|{'est' if est else 'no'}|{dp}"] = res.x
    np.savez(out, **states)


def compare(a: str, b: str) -> None:
    A, B = np.load(a), np.load(b)
    print("| flight | samples | max abs state difference |")
    print("|---|---|---|")
    for key in A.files:
        xa, xb = A[key], B[key]
        diff = (np.abs(xa - xb).max() if xa.shape == xb.shape else float("inf"))
        print(f"| {key} | {len(xa)} / {len(xb)} | {diff:.1e} |")


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        fly_all(sys.argv[1])
