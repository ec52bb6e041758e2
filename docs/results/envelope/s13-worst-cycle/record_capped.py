"""Record two QPs of track-keep-out whose scaled hard attempt (`qp.scaled_hard_attempt`) runs
to its cap in a fresh solver too: "zero", whose soft QP then needs no slack, and "slack",
whose soft QP needs one. `inexact_penalty.py` judges them (HiGHS, quadprog).

Flight: ST-MPC, track-keep-out, grid point dp = (0.02, -0.02, 0.02, -0.1), settings
qp.scaled_hard_attempt and qp.hard_attempt_after_slack.
Usage: python record_capped.py OUT.npz
"""

import dataclasses
import sys

import numpy as np

import flightctl
from flightctl.campaign.command import apply_sets
from flightctl.qp import ProxQPSolver, SolveStatus
from sitl.closed_loop import fly

found = []
_solve = ProxQPSolver.solve


def solve(self, dx0, deadline=None, hard_first=True, certify_slack=None):
    soft_before = self.soft_solves
    sol = _solve(self, dx0, deadline, hard_first=hard_first, certify_slack=certify_slack)
    if (self.hard is not None and hard_first and self.soft_solves > soft_before
            and sol.status.ok):
        p = self.problem
        q = dataclasses.replace(p, g=p.g + p.G_x0 @ dx0, G_x0=np.zeros_like(p.G_x0),
                                row_lower=p.row_lower - p.C_x0 @ dx0,
                                row_upper=p.row_upper - p.C_x0 @ dx0,
                                C_x0=np.zeros_like(p.C_x0))
        found.append((q, self, float(sol.slack.max())))
    return sol


ProxQPSolver.solve = solve
sc = apply_sets(flightctl.load_scenario("track-keep-out"),
                {"qp.scaled_hard_attempt": True, "qp.hard_attempt_after_slack": True})
c = flightctl.make_controller("st-mpc", sc)
settings = c.rti.scenario.controller.qp
fly(sc, c, dp=[0.02, -0.02, 0.02, -0.1])
ProxQPSolver.solve = _solve
print(f"{len(found)} failed hard attempts followed by the soft QP")
saved = {}
for q, s, slack in found:
    f = ProxQPSolver(s.n_u // 4, s.n_rows, settings, s.slack_penalty,
                     slack_group=np.argmax(s._group_matrix, axis=1), row_sides=(s._lower, s._upper))
    f.load(q)
    sol = f.solve(np.zeros(13))
    status = str(f.hard.qp.results.info.status).split(".")[-1]
    kind = "zero" if slack <= 1e-9 else "slack"
    print(f"flight slack {slack:.2g}; fresh attempt {status}, soft solves {f.soft_solves}, "
          f"soft slack {float(sol.slack.max()):.2g}")
    if (kind not in saved and f.soft_solves == 1 and sol.status is SolveStatus.SOLVED
            and status == "PROXQP_MAX_ITER_REACHED"):
        saved[kind] = dict(H=q.H, g=q.g, C=q.C, row_lower=q.row_lower, row_upper=q.row_upper,
                           box_lower=q.box_lower, box_upper=q.box_upper)
np.savez_compressed(sys.argv[1], **{f"{k}_{n}": v for k, d in saved.items() for n, v in d.items()},
                    group=np.argmax(s._group_matrix, axis=1), has_lower=s._lower,
                    has_upper=s._upper, slack_penalty=s.slack_penalty)
print("saved", sorted(saved))
