"""Every top-level soft QP of a flight that ended with a slack above SLACK_TOL or was
escalated (`qp.penalty_escalations`), judged offline: HiGHS's feasibility margin of its hard
QP (min t with every row widened by t, du in the box; < 0: feasible), whether its own row
multipliers prove it infeasible (`infeasibility_margin` > 0 at SLACK_TOL, whole y or one
slack group's), its final slack, the escalated re-solves it ran and its ProxQP iterations.
Usage (cwd = the tree): python probe_slacks.py SCENARIO KIND dp1,dp2,dp3,dp4 [KEY=VALUE ...]
>> out.jsonl (one line per such QP, then one summary line per flight); PROBE_NPZ=path: the
QPs themselves too (q<n>_H ... in the order of the lines)"""
import dataclasses
import json
import os
import sys

import numpy as np

sys.path.insert(0, "tests")
from test_declared_infeasible import _lp_margin  # noqa: E402

import flightctl  # noqa: E402
from flightctl import rti as rtim  # noqa: E402
from flightctl.campaign.command import apply_sets, parse_sets  # noqa: E402
from flightctl.qp import ProxQPSolver, infeasibility_margin  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

TOL = rtim.SLACK_TOL
PHASE = ["t"]
found = []
_solve = ProxQPSolver.solve


def solve(self, dx0, deadline=None, hard_first=True, certify_slack=None):
    before = (self.soft_solves, getattr(self, "escalated_solves", 0))
    nested = getattr(self, "_escalation_depth", 0) > 0
    sol = _solve(self, dx0, deadline, hard_first, certify_slack)
    if nested or not self.soft or self.soft_solves == before[0] or not sol.status.ok:
        return sol
    escalated = getattr(self, "escalated_solves", 0) - before[1]
    if sol.slack.max() > TOL or escalated:
        p = self.problem
        q = dataclasses.replace(p, g=p.g + p.G_x0 @ dx0, G_x0=np.zeros_like(p.G_x0),
                                row_lower=p.row_lower - p.C_x0 @ dx0,
                                row_upper=p.row_upper - p.C_x0 @ dx0,
                                C_x0=np.zeros_like(p.C_x0))
        found.append((PHASE[0], q, self, sol, escalated))
    return sol


_untight = rtim.RTI._solve_untightened
_rsolve = rtim.RTI.solve


def untightened(self, *a, **k):
    PHASE[0] = "u"
    return _untight(self, *a, **k)


def rti_solve(self, *a, **k):
    PHASE[0] = "t"
    return _rsolve(self, *a, **k)


ProxQPSolver.solve = solve
rtim.RTI._solve_untightened = untightened
rtim.RTI.solve = rti_solve
name, kind = sys.argv[1], sys.argv[2]
dp = None if sys.argv[3] == "nominal" else [float(v) for v in sys.argv[3].split(",")]
sc = apply_sets(flightctl.load_scenario(name), parse_sets(sys.argv[4:]))
c = flightctl.make_controller(kind, sc)
res = fly(sc, c, dp=dp)
ProxQPSolver.solve = _solve
z = np.zeros(13)
DUMP = {}
for n, (phase, q, s, sol, escalated) in enumerate(found):
    if os.environ.get("PROBE_NPZ"):   # the QPs themselves, for offline study
        for key in ("H", "g", "C", "row_lower", "row_upper", "box_lower", "box_upper"):
            DUMP[f"q{n}_{key}"] = getattr(q, key)
    group = np.argmax(s._group_matrix, axis=1)
    y = sol.row_multipliers
    per_group = [int(k) for k in range(s.n_s) if np.any(group == k)
                 and infeasibility_margin(q, z, np.where(group == k, y, 0.0), TOL) > 0]
    print(json.dumps(dict(scenario=name, kind=kind, dp=dp, sets=sys.argv[4:], phase=phase,
                          lp_margin=float(_lp_margin(q, z)), slack=float(sol.slack.max()),
                          escalated=escalated, iters=int(sol.iterations),
                          proved=bool(infeasibility_margin(q, z, y, TOL) > 0),
                          proved_group=per_group)), flush=True)
if DUMP:
    s = c.rti.solver
    np.savez_compressed(os.environ["PROBE_NPZ"], group=np.argmax(s._group_matrix, axis=1),
                        has_lower=s._lower, has_upper=s._upper, slack_penalty=s.slack_penalty,
                        **DUMP)
print(json.dumps(dict(scenario=name, kind=kind, dp=dp, sets=sys.argv[4:], flight=True,
                      success=bool(res.success), reason=res.failure_reason,
                      soft_with_slack=int(sum(f[3].slack.max() > TOL for f in found)))), flush=True)
