"""Failed hard attempts on track-keep-out with both settings (qp.scaled_hard_attempt,
qp.hard_attempt_after_slack): their ProxQP status, whether the soft QP then needed a slack,
and whether a fresh equilibration of the same scaled hard QP solves them.
Usage (PYTHONPATH = the branch tree): python probe_keep_out.py"""
import collections
import dataclasses

import flightctl
from flightctl import qp as qpm
from flightctl.campaign.command import apply_sets
from sitl.closed_loop import fly

stats = collections.Counter()
_solve = qpm.ProxQPSolver.solve
_init = qpm.ProxQPSolver.__init__


def solve(self, dx0, deadline=None, hard_first=True, certify_slack=None):
    soft_before = self.soft_solves
    sol = _solve(self, dx0, deadline, hard_first=hard_first, certify_slack=certify_slack)
    if (self.hard is not None and hard_first and self.soft_solves > soft_before
            and sol.status.ok):
        zero = float(sol.slack.max()) <= 1e-7
        status = str(self.hard.qp.results.info.status).split(".")[-1]
        h = self.hard
        fresh = qpm.ProxQPSolver(h.n_u // 4, h.n_rows, self._settings,
                                 fresh_equilibration=True, row_scaled=True)
        fresh.qp.settings.eps_primal_inf = qpm.RETRY_EPS_PRIMAL_INF
        fresh.load(self.problem)
        r = fresh.solve(dx0)
        stats[(status, "zero slack" if zero else "slack", "fresh: " + r.status.value)] += 1
    return sol


def init(self, *a, **k):
    _init(self, *a, **k)
    self._settings = dataclasses.replace(
        a[2], max_iter=min(a[2].max_iter, qpm.HARD_FIRST_MAX_ITER))


qpm.ProxQPSolver.solve = solve
qpm.ProxQPSolver.__init__ = init
sc = apply_sets(flightctl.load_scenario("track-keep-out"),
                {"qp.scaled_hard_attempt": True, "qp.hard_attempt_after_slack": True})
for kind in ("st-mpc", "zoro"):
    for dp in ([0.02, -0.02, 0.02, -0.1], None):
        fly(sc, flightctl.make_controller(kind, sc), dp=dp)
for key, n in sorted(stats.items()):
    print(key, n)
