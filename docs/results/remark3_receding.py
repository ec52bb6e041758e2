"""Remark 3, receding: leave a tightened-only input bound out of the gain of ITS OWN stage
only, keep it (active) at the later stages (issue 14, found while measuring coverage).

Why: the gain the vehicle is flown with at t_{k+i} is F_{0|0} of the QP solved there. That
QP's own first input has the nominal bounds (rho_0 = 0), but its later stages are
tightened, and where a tightened bound is active the first input must do the work the
later ones cannot: its gain is larger than the gain of a problem without those bounds.
Remark 3 as the paper states it drops them at every stage, so stage 1 of the tubes is
too small wherever tightened bounds are active (track-B: 81-90 % of stage-1 entries
covered, every tube_gains setting). Here the Riccati recursion propagates the cost-to-go
with every active bound (tightened included) and takes each stage's gain with that
stage's own tightened-only bounds left out. A patch of this script only (Riccati route;
the KKT-LU equivalent is one tail KKT per stage, not written):

    python docs/results/remark3_receding.py {paper-remark3 | shifted} [--samples 30]
"""

import argparse
import json

import numpy as np

from flightctl import controllers, load_scenario
from flightctl.coverage import measure_coverage
from flightctl.gains import ActiveSet, regularised_stage_hessians, tube_gain_problem
from flightctl.model import NU

MT = controllers.MULTIPLIER_TOL


def _gains(self, qp, sol):
    """Stage gains with the tightened-only bounds left out at their own stage only."""
    r3 = self.active_set(qp, sol)
    mu_u = np.abs(sol.box_multipliers)
    allset = ActiveSet(np.where(mu_u > MT, mu_u, 0.0), r3.state_multiplier)
    varrho = self.scenario.controller.prox_regularisation
    A, B, Hx, Hu, _, _ = tube_gain_problem(self.tube_gains, qp.A, qp.B, qp.costs.Hx,
                                           qp.costs.Hu, r3, varrho, qp.x_bar, self.dare)
    Qa, Ra = regularised_stage_hessians(Hx, Hu, allset, varrho)
    _, Rr = regularised_stage_hessians(Hx, Hu, r3, varrho)
    N = A.shape[0]
    K = np.empty((N, NU, 13))
    P = Qa[N]
    for i in range(N-1, -1, -1):
        BtP = B[i].T @ P
        K[i] = -np.linalg.solve(Rr[i] + BtP @ B[i], BtP @ A[i])
        Ka = -np.linalg.solve(Ra[i] + BtP @ B[i], BtP @ A[i])
        P = Qa[i] + A[i].T @ P @ (A[i] + B[i] @ Ka)
        P = 0.5 * (P + P.T)
    return K


CASES = (("track-A", 3.0, {}), ("track-B", 3.0, {}), ("track-B", 6.0, {}),
         ("track-B-yaw", 3.0, {}), ("track-B-yaw", 6.0, {}),
         ("aperture", 0.3, {"horizon": 25, "weights.velocity": 0.05}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("variant", choices=("paper-remark3", "shifted"))
    ap.add_argument("--samples", type=int, default=30)
    ap.add_argument("--tube-gains", default="infinite-tail")
    args = ap.parse_args()
    if args.variant == "shifted":
        controllers.Controller._gains = _gains
    for name, at_s, ov in CASES:
        r = measure_coverage(load_scenario(name), "st-mpc", at_s, args.samples,
                             nominal_rmse=False, tube_gains=args.tube_gains, **ov)
        print(json.dumps({"variant": args.variant, "tube_gains": args.tube_gains,
                          "scenario": name, "at_s": at_s, "samples": r.samples,
                          "failed": r.failed, "whole": r.overall,
                          "per_stage": [round(v, 4) for v in r.per_stage],
                          "worst_stage": float(r.per_stage[1:].min()),
                          "rho_max_1": float(r.rho_max[1]),
                          "deviation_max_1": float(r.deviation_max[1])}), flush=True)


if __name__ == "__main__":
    main()
