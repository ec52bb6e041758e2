"""Where and why adaptive ST-MPC's track-B maximum deviation exceeds adaptive zoRO's.

    python docs/results/wave3/full-s9/diagnose.py [GX GY GZ MP] > diagnose_g0449.txt

Flies the nominal (dp = 0) and the perturbed flight of ST-MPC and zoRO with estimation
(main's defaults, extra settings as `--set`-style KEY=JSON arguments after the four dp
values), and prints: the deviation over time, its components at the maximum, each flight's
error to the reference, the cross deviations (ST-MPC's perturbed flight against zoRO's
nominal and back), the input tube radii at stage 1 and the tube weight's half-widths.
"""

import json
import sys

import numpy as np

from flightctl.campaign.tasks import deviation
from flightctl.controllers import make_controller
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly

KINDS = ("st-mpc", "zoro")


def main():
    dp = [float(v) for v in sys.argv[1:5]] if len(sys.argv) >= 5 else [0.04, 0.04, 0.02, 0.1]
    extra = {k: json.loads(v) for k, v in (a.split("=", 1) for a in sys.argv[5:])}
    settings = {"estimation.enabled": True, **extra}
    sc = load_scenario("track-B")
    f = {}
    for kind in KINDS:
        for tag, d in (("nom", [0.0] * 4), ("pert", dp)):
            f[kind, tag] = fly(sc, make_controller(kind, sc, **settings),
                               dp=np.array(d), log_tubes=True)
    t = f[KINDS[0], "nom"].t
    ref = sc.reference(t)[0]
    e = {k: deviation(f[k, "pert"].r, f[k, "nom"].r) for k in KINDS}
    print(f"track-B, dp = {dp}, settings {settings}")
    for k in KINDS:
        i = int(np.argmax(e[k]))
        print(f"{k}: max deviation {e[k][i]:.4f} m at t = {t[i]:.2f} s, components "
              f"(pert - nom) {np.round(f[k, 'pert'].r[i] - f[k, 'nom'].r[i], 4).tolist()}, "
              f"RMSE {np.sqrt(np.mean(e[k] ** 2)):.4f}; capped radii "
              f"{f[k, 'nom'].capped_radii} / {f[k, 'pert'].capped_radii} (nom / pert)")
    a, b = KINDS
    print(f"cross: {a} pert vs {b} nom {deviation(f[a, 'pert'].r, f[b, 'nom'].r).max():.4f}, "
          f"{b} pert vs {a} nom {deviation(f[b, 'pert'].r, f[a, 'nom'].r).max():.4f}, "
          f"max |{a} nom - {b} nom| {deviation(f[a, 'nom'].r, f[b, 'nom'].r).max():.4f}, "
          f"max |{a} pert - {b} pert| {deviation(f[a, 'pert'].r, f[b, 'pert'].r).max():.4f}")
    print("\n t [s] | dev " + " ".join(f"{k:>7}" for k in KINDS)
          + " | z - z_ref nom / pert " + " ".join(f"{k:>15}" for k in KINDS)
          + " | rho stage 1 max (pert) " + " ".join(f"{k:>6}" for k in KINDS)
          + " | W half m_p kg, gx mm | rotors pert (" + a + ")")
    for i in list(range(0, 40, 2)) + list(range(40, 100, 10)) + list(range(100, 600, 100)):
        z = " ".join(f"{f[k, 'nom'].r[i][2] - ref[i][2]:+.4f}/"
                     f"{f[k, 'pert'].r[i][2] - ref[i][2]:+.4f}" for k in KINDS)
        rho = " ".join(f"{f[k, 'pert'].rho_u[i][1:].max():.4f}" for k in KINDS)
        w = f[a, "pert"].estimation["series"]["param_halfwidth"][i]
        dev = " ".join(f"{e[k][i]:.4f} " for k in KINDS)
        print(f"{t[i]:6.2f} | {dev}| {z} | {rho} | {w[3]:.4f}, {1e3 * w[0]:.2f} | "
              f"{np.round(f[a, 'pert'].u[i], 2).tolist()}")
    est = f[a, "pert"].estimation["series"]
    err, std = np.abs(np.array(est["p_error"])), np.array(est["p_std"])
    print("\nestimate (ST-MPC, perturbed): |error| / std of m_p [kg] at t = 0.02, 0.04, 0.1, "
          "0.3, 1 s: " + ", ".join(f"{err[i, 3]:.1e}/{std[i, 3]:.1e}" for i in (1, 2, 5, 15, 50)))


if __name__ == "__main__":
    main()
