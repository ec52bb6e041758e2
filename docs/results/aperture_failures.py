"""Why the aperture flights fail at N = 25, Q_v = 0.05, and what three remedies do.

A 72-point sub-grid of P (3 x 3 x 2 x 4 points, endpoints +-dp_max included) flown with
one footprint treatment per call; one JSON line per controller on stdout:

    python docs/results/aperture_failures.py --variant VARIANT [--horizon 25] [--qv 0.05]

VARIANT:
  base        the product: footprint membership of (37) at the RTI linearisation point,
              and a tightened QP that fails is solved again with the nominal bounds
              (`RTI._solve_untightened`: the tightening must not make a QP infeasible
              by itself)
  strict      the paper's ST-MPC: the same without that second solve
  inflate     base, with membership tested on the footprint grown by one step's travel
              |v_xy| dt
  commit      base, with a flight time once planned over the footprint kept constrained
              on later cycles until the plan has passed the far side (time hysteresis)
Each failed QP is also checked for feasibility with an LP (HiGHS), so the line says
whether `max_iter_reached` meant "infeasible" or "ran out of budget". Each variant is a
patch of this script only; the product is unchanged.
"""

import argparse
import itertools
import json

import numpy as np
from scipy.optimize import linprog

from flightctl import load_scenario, make_controller
from flightctl import ocp as ocp_module
from flightctl import rti as rti_module
from sitl.closed_loop import fly

DP_MAX = np.array([0.02, 0.02, 0.01, 0.1])
SUBGRID = (3, 3, 2, 4)


def _inflated_membership(aperture):
    original = ocp_module.ApertureConstraint.linearise

    def linearise(self, x_bar, tube_radius_m=None):
        rows = original(self, x_bar, tube_radius_m)
        grow_m = np.linalg.norm(x_bar[1:, 3:5], axis=1) * self.dt_s
        xy = x_bar[1:, :2]
        rows.active_stage = ((xy[:, 0] >= aperture.x_range[0] - grow_m)
                             & (xy[:, 0] <= aperture.x_range[1] + grow_m)
                             & (xy[:, 1] >= aperture.y_range[0] - grow_m)
                             & (xy[:, 1] <= aperture.y_range[1] + grow_m))
        return rows
    return linearise


def _committed_membership():
    """Time hysteresis: the interval of flight times with rows is carried to the next cycle."""
    original = ocp_module.ApertureConstraint.linearise
    original_prepare = rti_module.RTI.prepare

    def prepare(self, t_s, rho_u=None, rho_h=None):
        self.constraint.t_s = t_s
        return original_prepare(self, t_s, rho_u, rho_h)

    def linearise(self, x_bar, tube_radius_m=None):
        rows = original(self, x_bar, tube_radius_m)
        over = rows.active_stage.copy()
        t_stage = self.t_s + self.dt_s * np.arange(1, self.N + 1)
        committed = getattr(self, "committed_s", None)
        if committed is not None:
            exited = ~over & (np.cumsum(over) > 0)  # outside, with an earlier stage over it
            rows.active_stage |= ((t_stage >= committed[0] - self.dt_s / 2)
                                  & (t_stage <= committed[1] + self.dt_s / 2) & ~exited)
        idx = np.flatnonzero(rows.active_stage)
        self.committed_s = None if idx.size == 0 else (t_stage[idx[0]], t_stage[idx[-1]])
        return rows
    return linearise, prepare


def _keep_the_failure(self, dx0):
    """The paper's ST-MPC: a failed tightened QP is a failed cycle."""
    return self.solver.solve(dx0)


def _feasibility_check(counts):
    original = rti_module.RTI.solve

    def solve(self, x_hat):
        sol, u, dx0 = original(self, x_hat)
        if not sol.status.ok:
            p, q = self.prepared, self.prepared.condensed
            act = p.rows.active_stage
            lo = (q.row_lower - q.C_x0 @ dx0)[act]
            hi = (q.row_upper - q.C_x0 @ dx0)[act]
            lp = linprog(np.zeros(q.H.shape[0]), A_ub=np.vstack([q.C[act], -q.C[act]]),
                         b_ub=np.concatenate([hi, -lo]),
                         bounds=np.column_stack([q.box_lower, q.box_upper]))
            counts["failed_qp_feasible" if lp.status == 0 else "failed_qp_infeasible"] += 1
        return sol, u, dx0
    return solve


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", choices=("base", "strict", "inflate", "commit"), required=True)
    ap.add_argument("--horizon", type=int, default=25)
    ap.add_argument("--qv", type=float, default=0.05)
    ap.add_argument("--controllers", default="mpc,st-mpc")
    args = ap.parse_args()
    scenario = load_scenario("aperture")
    counts = {"relaxed_cycles": 0, "failed_qp_feasible": 0, "failed_qp_infeasible": 0}
    if args.variant == "inflate":
        ocp_module.ApertureConstraint.linearise = _inflated_membership(scenario.aperture)
    elif args.variant == "commit":
        ocp_module.ApertureConstraint.linearise, rti_module.RTI.prepare = _committed_membership()
    elif args.variant == "strict":
        rti_module.RTI._solve_untightened = _keep_the_failure
    rti_module.RTI.solve = _feasibility_check(counts)
    grid = list(itertools.product(*[np.linspace(-1.0, 1.0, n) * d
                                    for n, d in zip(SUBGRID, DP_MAX, strict=True)]))
    for kind in args.controllers.split(","):
        counts.update(dict.fromkeys(counts, 0))
        succeeded = 0
        for dp in grid:
            controller = make_controller(kind, scenario, horizon=args.horizon,
                                         **{"weights.velocity": args.qv})
            controller.rti.constraint.dt_s = controller.rti.dt_s
            succeeded += bool(fly(scenario, controller, dp=np.array(dp)).success)
            counts["relaxed_cycles"] += controller.diagnostics.relaxed_solves
        print(json.dumps(dict(variant=args.variant, horizon=args.horizon, qv=args.qv,
                              controller=kind, succeeded=succeeded, runs=len(grid), **counts)),
              flush=True)


if __name__ == "__main__":
    main()
