"""Record the QPs a flight hands to its soft solver (issue 11 §3, closest-feasible probe).

Per call of a soft `ProxQPSolver.solve` (the hard attempt + soft QP path of the product):
the condensed QP as solved (H, g + G_x0 dx0, C, row bounds shifted by C_x0 dx0, box), the
solver's groups and row sides, what the call did (hard attempt's status, whether the soft
QP ran, its largest slack, the call's ProxQP iterations and its CPU). Saves the calls whose
soft QP ran (infeasible or near-infeasible) and every 10th call that the hard attempt
solved (feasible), to an npz per flight.

Usage: python harvest.py SCENARIO KIND DPS OUT.npz [KEY=VALUE ...]   (DPS as worst_cycle.py)
"""

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from worst_cycle import parse_dps  # noqa: E402

import flightctl  # noqa: E402
from flightctl import qp as qpm  # noqa: E402
from flightctl.campaign.command import apply_sets, parse_sets  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

RECORD = []
_orig = qpm.ProxQPSolver.solve


def _solve(self, dx0, deadline=None, hard_first=True, certify_slack=None):
    if not self.soft:
        return _orig(self, dx0, deadline, hard_first, certify_slack)
    p = self.problem
    soft0, hard = self.soft_solves, {}
    hs = self.hard.solve

    def hard_solve(d, dl=None):
        s = hs(d, dl)
        hard["status"] = s.status.value
        hard["it"] = s.iterations
        return s
    self.hard.solve = hard_solve
    t0 = time.thread_time()
    sol = _orig(self, dx0, deadline, hard_first, certify_slack)
    cpu = time.thread_time() - t0
    del self.hard.solve
    soft = self.soft_solves > soft0
    n = len(RECORD)
    keep = soft or (sol.status.ok and n % 10 == 0)
    shift = p.C_x0 @ dx0
    RECORD.append(dict(
        keep=keep, soft=soft, hard_status=hard.get("status", ""), hard_it=hard.get("it", 0),
        status=sol.status.value, slack=float(sol.slack.max()) if sol.slack is not None else 0.0,
        it=sol.iterations, cpu_ms=cpu * 1e3, hard_first=hard_first,
        certify=certify_slack is not None,
        H=p.H if keep else None, g=(p.g + p.G_x0 @ dx0) if keep else None,
        C=p.C if keep else None, lo=(p.row_lower - shift) if keep else None,
        hi=(p.row_upper - shift) if keep else None,
        bl=p.box_lower.copy() if keep else None, bu=p.box_upper.copy() if keep else None,
        du=sol.du.copy() if keep else None))
    return sol


qpm.ProxQPSolver.solve = _solve


def main():
    name, kind, dps, out = sys.argv[1:5]
    sc = apply_sets(flightctl.load_scenario(name), parse_sets(sys.argv[5:]))
    blobs = {}
    for j, dp in enumerate(parse_dps(dps)):
        RECORD.clear()
        c = flightctl.make_controller(kind, sc)
        res = fly(sc, c, dp=dp)
        s = c.rti.solver
        kept = [r for r in RECORD if r["keep"]]
        print(f"{name} {kind} dp={dp}: success {res.success} calls {len(RECORD)} "
              f"soft {sum(r['soft'] for r in RECORD)} kept {len(kept)}", flush=True)
        for i, r in enumerate(kept):
            for k, v in r.items():
                if k != "keep":
                    blobs[f"f{j}_q{i}_{k}"] = np.asarray(v)
        blobs[f"f{j}_success"] = np.asarray(res.success)
        blobs[f"f{j}_dp"] = np.asarray(dp)
    blobs["group"] = np.tile(np.arange(c.rti.constraint.n_rows), c.N)
    blobs["has_lower"], blobs["has_upper"] = s._lower, s._upper
    blobs["slack_penalty"] = np.asarray(s.slack_penalty)
    st = c.rti.solver.qp.settings
    blobs["eps_abs"], blobs["max_iter"] = np.asarray(st.eps_abs), np.asarray(st.max_iter)
    blobs["max_iter_in"] = np.asarray(st.max_iter_in)
    np.savez_compressed(out, **blobs)


if __name__ == "__main__":
    main()
