"""Record the dive's deep-slack soft QPs that ProxQP takes 200-270 iterations to solve with
max_iter_in = 20, for tests/test_soft_max_iter_in.py: MPC at dp = (0.04, 0, -0.02, 0.06) (a
failing flight: its soft QPs need slacks of 0.5-1 late in the dive), both s12 settings. The
first soft QP solved in flight with more than 150 iterations is saved, dx0 folded into g and
the row bounds.
Usage: python record_deep_slack.py OUT.npz"""
import dataclasses
import sys

import numpy as np

import flightctl
from flightctl.campaign.command import apply_sets
from flightctl.qp import ProxQPSolver
from sitl.closed_loop import fly

found = []
_solve = ProxQPSolver.solve


def solve(self, dx0, deadline=None, hard_first=True, certify_slack=None):
    before = self.soft_solves
    sol = _solve(self, dx0, deadline, hard_first=hard_first, certify_slack=certify_slack)
    if (self.soft and self.soft_solves > before and sol.status.ok and not found
            and int(self.qp.results.info.iter) > 150):
        p = self.problem
        found.append((dataclasses.replace(p, g=p.g + p.G_x0 @ dx0,
                                          row_lower=p.row_lower - p.C_x0 @ dx0,
                                          row_upper=p.row_upper - p.C_x0 @ dx0),
                      self, int(self.qp.results.info.iter), float(sol.slack.max())))
    return sol


ProxQPSolver.solve = solve
sc = apply_sets(flightctl.load_scenario("dive"),
                {"qp.scaled_hard_attempt": True, "qp.hard_attempt_after_slack": True})
c = flightctl.make_controller("mpc", sc)
settings = c.rti.scenario.controller.qp
fly(sc, c, dp=[0.04, 0.0, -0.02, 0.06])
ProxQPSolver.solve = _solve
q, s, it, slack = found[0]
print(f"soft QP with {it} iterations in flight, slack {slack:.3g}")
np.savez_compressed(sys.argv[1], H=q.H, g=q.g, C=q.C, row_lower=q.row_lower,
                    row_upper=q.row_upper, box_lower=q.box_lower, box_upper=q.box_upper,
                    group=np.argmax(s._group_matrix, axis=1), has_lower=s._lower,
                    has_upper=s._upper, slack_penalty=s.slack_penalty,
                    eps_abs=settings.eps_abs, max_iter=settings.max_iter)
