"""Record a tightened QP that ProxQP's hard attempt declares primal infeasible although it is
feasible (the soft QP solves it with zero slack; HiGHS agrees), and that a fresh solver with
the default settings declares too, for tests/test_scaled_hard_attempt.py.

Flight: ST-MPC-LQR, aperture-low, N = 25, Q_v = 0.05, nominal plant, default settings.
Usage: python record_declared.py OUT.npz
"""

import dataclasses
import sys

import numpy as np

import flightctl
from flightctl.campaign.command import apply_sets
from flightctl.qp import ProxQPSolver
from sitl.closed_loop import fly

found = []
_solve = ProxQPSolver.solve


def _fresh(q, s, scaled):
    settings = dataclasses.replace(s.settings_used, scaled_hard_attempt=scaled)
    f = ProxQPSolver(s.n_u // 4, s.n_rows, settings, s.slack_penalty,
                     slack_group=np.argmax(s._group_matrix, axis=1), row_sides=(s._lower, s._upper))
    f.load(q)
    sol = f.solve(np.zeros(13))
    return f, sol


def solve(self, dx0, deadline=None, hard_first=True, certify_slack=None):
    soft_before = self.soft_solves
    sol = _solve(self, dx0, deadline, hard_first=hard_first, certify_slack=certify_slack)
    if (self.hard is not None and hard_first and self.soft_solves > soft_before
            and sol.status.ok and float(sol.slack.max()) == 0.0 and len(found) < 40):
        p = self.problem
        q = dataclasses.replace(p, g=p.g + p.G_x0 @ dx0, G_x0=np.zeros_like(p.G_x0),
                                row_lower=p.row_lower - p.C_x0 @ dx0,
                                row_upper=p.row_upper - p.C_x0 @ dx0,
                                C_x0=np.zeros_like(p.C_x0))
        found.append((q, self))
    return sol


ProxQPSolver.solve = solve
sc = apply_sets(flightctl.load_scenario("aperture-low"), {"horizon": 25, "weights.velocity": 0.05})
c = flightctl.make_controller("st-mpc-lqr", sc)
settings = c.rti.scenario.controller.qp
fly(sc, c)
ProxQPSolver.solve = _solve
print(f"{len(found)} attempts declared infeasible where the soft QP found zero slack")
for q, s in found:
    s.settings_used = settings
    off, sol_off = _fresh(q, s, False)
    on, sol_on = _fresh(q, s, True)
    print(f"fresh default: soft solves {off.soft_solves}, slack {sol_off.slack.max():.2g}; "
          f"scaled: soft solves {on.soft_solves}, status {sol_on.status.value}, "
          f"iterations {sol_on.iterations}")
    if off.soft_solves == 1 and on.soft_solves == 0 and sol_on.status.ok:
        n_slack = len(s._group_matrix[0])
        np.savez_compressed(sys.argv[1], H=q.H, g=q.g, C=q.C, row_lower=q.row_lower,
                            row_upper=q.row_upper, box_lower=q.box_lower,
                            box_upper=q.box_upper, group=np.argmax(s._group_matrix, axis=1),
                            has_lower=s._lower, has_upper=s._upper,
                            slack_penalty=s.slack_penalty, n_slack=n_slack,
                            eps_abs=settings.eps_abs, max_iter=settings.max_iter,
                            max_iter_in=settings.max_iter_in)
        print("saved")
        break
