"""Record the tightened QPs of grid flights, for offline tests of a-priori infeasibility
proofs: per tightened cycle (soft rows, not strict) the condensed QP's row data and box at
the feedback (C, row bounds shifted by dx0, box), whether it was the first cycle of an
infeasible stretch (no certificate of the last cycle), and what the code decided
(infeasible: re-solved untightened), with the ProxQP iterations of the cycle.

Every QP decided infeasible, or whose hard attempt failed, is saved; of the others every
4th (to check that no test "proves" a feasible QP).

Usage: python record_qps.py SCENARIO KINDS DPS OUT.npz [KEY=VALUE ...]  (DPS as worst_cycle.py)
"""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from worst_cycle import parse_dps  # noqa: E402

import flightctl  # noqa: E402
from flightctl import qp as qpm  # noqa: E402
from flightctl import rti as rtim  # noqa: E402
from flightctl.campaign.command import parse_sets  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

STATE = {"hard_failed": False, "iterations": 0}
_psolve = qpm.ProxQPSolver.solve


def _solve(self, dx0, deadline=None, hard_first=True, certify_slack=None):
    sol = _psolve(self, dx0, deadline, hard_first=hard_first, certify_slack=certify_slack)
    if self.hard is None:
        STATE["iterations"] += sol.iterations
        if not sol.status.ok and self.n_rows:
            STATE["hard_failed"] = True
    return sol


qpm.ProxQPSolver.solve = _solve
_rsolve = rtim.RTI.solve
RECORDS = []


def _rti_solve(self, x_hat, deadline=None):
    p = self.prepared
    q = p.condensed
    dx0 = rtim.align_quaternion(x_hat, p.x_bar[0]) - p.x_bar[0]
    tightened = bool(np.any(p.rho_u > 0.0) or np.any(p.rows.rho > 0.0))
    fallback = tightened and not self.strict and self.solver.soft
    snap = None
    if fallback:
        shift = q.C_x0 @ dx0
        snap = dict(C=q.C.copy(), lo=q.row_lower - shift, hi=q.row_upper - shift,
                    bl=q.box_lower.copy(), bu=q.box_upper.copy(),
                    first=self._certificate is None)
    soft_before = self.solver.soft_solves
    STATE["hard_failed"], STATE["iterations"] = False, 0
    it_before = STATE["iterations"]
    out = _rsolve(self, x_hat, deadline)
    if fallback:
        infeasible = self._certificate is not None or self.last_solve_relaxed
        snap.update(infeasible=infeasible, hard_failed=STATE["hard_failed"],
                    soft=self.solver.soft_solves > soft_before,
                    iterations=STATE["iterations"] - it_before)
        RECORDS.append(snap)
    return out


rtim.RTI.solve = _rti_solve


def main():
    name, kinds, dps, out = sys.argv[1], sys.argv[2].split(","), parse_dps(sys.argv[3]), sys.argv[4]
    overrides = parse_sets(sys.argv[5:])
    sc = flightctl.load_scenario(name)
    arrays = {}
    n = 0
    for kind in kinds:
        for f, dp in enumerate(dps):
            RECORDS.clear()
            c = flightctl.make_controller(kind, sc, **overrides)
            R = c.rti.constraint.n_rows
            fly(sc, c, dp=dp)
            k = 0
            for cyc, r in enumerate(RECORDS):
                keep = r["infeasible"] or r["hard_failed"] or r["soft"]
                k += not keep
                if not keep and k % 4:
                    continue
                key = f"{kind}/{f}/{cyc}"
                for name_, v in r.items():
                    arrays[f"{key}/{name_}"] = np.asarray(v)
                arrays[f"{key}/R"] = np.asarray(R)
                n += 1
            print(name, kind, f, len(RECORDS), "tightened cycles,",
                  sum(r["infeasible"] for r in RECORDS), "infeasible,",
                  sum(r["infeasible"] and r["first"] for r in RECORDS), "first", flush=True)
    np.savez_compressed(out, **arrays)
    print("saved", n, "QPs to", out)


if __name__ == "__main__":
    main()
