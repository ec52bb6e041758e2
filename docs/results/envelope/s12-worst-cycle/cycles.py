"""Per cycle, every piece of QP work it did, counted (deterministic) and timed (CPU), for
the whole-cycle cost model of `model.py` (issue 11 §3: no cycle may cost more than 1.5x its
flight's median cycle because of infeasibility).

Runs with whatever `flightctl` is on PYTHONPATH (base or branch). It wraps, with exclusive
CPU accounting (a wrapped call's time less that of the wrapped calls inside it):

- `ProxQPSolver.solve`: one item per ProxQP solve that ran, role 'h' (the hard attempt
  solver, or the plain hard solver of a QP without soft rows), 'r' (the row-scaled retry,
  `qp.retry_declared_infeasible` / `qp.scaled_hard_attempt`), 's' (the soft QP itself);
  phase 't' (the cycle's first QP: tightened, or plain for MPC) or 'u' (the untightened
  re-solve); its ProxQP iterations (`info.iter`), outer ones (`info.iter_ext`) and
  proximal-parameter updates (`info.mu_updates`, each a refactorisation);
- `ProxQPSolver._load_own`: one item per QP load (role, whether it recomputed the
  equilibration, in the preparation or the feedback phase);
  items are [type q/l/c, role or test, phase, iterations | stale | proved, outer | depth,
  exclusive CPU ms, mu_updates, the soft QP's largest slack];
- the certificate tests (`proves_infeasible`, `a_priori_certificate`, `_proved`,
  `_proved_before_retry`): one item per outermost call;
- everything else of the cycle (linearisation, costs, rows, gains, tubes, condensing,
  bookkeeping) is its `rest`: prep + feedback CPU less the items above.

Per cycle also the cycle's final QP (the hard QP with the bounds it ended with), solved
alone by a fresh dense ProxQP from du = 0 (as s11-worst-cycle/alone.py; outside the
cycle's timing): what the cycle would have cost had that QP been solved at once.

Usage: python cycles.py SCENARIO KINDS DPS [KEY=VALUE ...] >> out.jsonl
"""

import json
import os
import sys
import time

import numpy as np
import proxsuite

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from worst_cycle import parse_dps  # noqa: E402

import flightctl  # noqa: E402
from flightctl import qp as qpm  # noqa: E402
from flightctl import rti as rtim  # noqa: E402
from flightctl.campaign.command import parse_sets  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

clock = time.process_time
CYCLE = {"items": [], "phase": "t", "in_prep": False, "final": None, "top": None}
STACK = []


def _wrap(cls, name, item):
    orig = getattr(cls, name)

    def wrapped(self, *a, **k):
        STACK.append(0.0)
        before = _snapshot(self)
        t0 = clock()
        out = orig(self, *a, **k)
        dt = clock() - t0
        child = STACK.pop()
        if STACK:
            STACK[-1] += dt
        rec = item(self, out, before, (dt - child) * 1e3, len(STACK))
        if rec is not None:
            CYCLE["items"].append(rec)
        return out

    setattr(cls, name, wrapped)


def _snapshot(s):
    return (s.soft_solves, s.preconditioner_updates, len(CYCLE["items"]))


def _role(s):
    top = CYCLE["top"]
    if top is None or s is top:
        return "s" if s.soft else "h"
    if s is top.hard:
        return "h"
    return "r"


def _solve_item(s, sol, before, ms, depth):
    own_ran = (not s.soft) or s.soft_solves > before[0]
    if not own_ran:   # the top soft solver returned its hard attempt's / retry's result
        return ("x", "", CYCLE["phase"], 0, 0, ms, 0, 0.0)
    nested = sum(it[3] for it in CYCLE["items"][before[2]:] if it[0] == "q")
    info = s.qp.results.info
    slack = float(np.max(sol.slack, initial=0.0)) if (s.soft and sol.slack is not None) else 0.0
    return ("q", _role(s), CYCLE["phase"], int(sol.iterations) - nested, int(info.iter_ext), ms,
            int(info.mu_updates), slack)


def _load_item(s, out, before, ms, depth):
    stale = s.preconditioner_updates > before[1] or not before[1] and s._row_pattern is not None
    return ("l", _role(s), "p" if CYCLE["in_prep"] else "f", int(bool(stale)), 0, ms, 0, 0.0)


def _cert_item(name):
    def item(s, out, before, ms, depth):
        return ("c", name, CYCLE["phase"], int(out is not None and out is not False), depth, ms,
                0, 0.0)
    return item


_wrap(qpm.ProxQPSolver, "solve", _solve_item)
_wrap(qpm.ProxQPSolver, "_load_own", _load_item)
for _name, _tag in (("proves_infeasible", "P"), ("a_priori_certificate", "A"),
                    ("_proved", "V"), ("_proved_before_retry", "B")):
    if hasattr(qpm.ProxQPSolver, _name):
        _wrap(qpm.ProxQPSolver, _name, _cert_item(_tag))

_untight = rtim.RTI._solve_untightened


def _untightened(self, *a, **k):
    CYCLE["phase"] = "u"
    return _untight(self, *a, **k)


rtim.RTI._solve_untightened = _untightened
_rsolve = rtim.RTI.solve


def _rti_solve(self, x_hat, deadline=None):
    out = _rsolve(self, x_hat, deadline)
    sol, _, dx0 = out
    CYCLE["final"] = (self.prepared.condensed, dx0.copy(), sol, self)
    return out


rtim.RTI.solve = _rti_solve


def _proxqp(H, g, C, lo, hi, bl, bu, settings, max_iter, eps_primal_inf=None):
    qp = proxsuite.proxqp.dense.QP(len(g), 0, C.shape[0], True)
    qp.settings.eps_abs = settings.eps_abs
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = max_iter
    qp.settings.max_iter_in = settings.max_iter_in
    qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
    if eps_primal_inf is not None:
        qp.settings.eps_primal_inf = eps_primal_inf
    qp.init(H, g, None, None, C, lo, hi, bl, bu)
    qp.solve(np.zeros(len(g)), None, None)
    i = qp.results.info
    return int(i.iter), int(i.iter_ext), str(i.status).split(".")[-1], int(i.mu_updates)


def alone(q, dx0, sol, rti, settings):
    """(role, iterations, outer, status, mu_updates) of the cycle's final QP solved alone:
    hard ('h'), the
    row-scaled hard QP where ProxQP declares that one infeasible too ('r'), or the soft QP
    where the cycle's solution needed a slack ('s')."""
    g = q.g + q.G_x0 @ dx0
    shift = q.C_x0 @ dx0
    needed = sol.slack is not None and float(np.max(sol.slack, initial=0.0)) > rtim.SLACK_TOL
    if not needed:
        a = _proxqp(q.H, g, q.C, q.row_lower - shift, q.row_upper - shift, q.box_lower,
                    q.box_upper, settings, settings.max_iter)
        if a[2] == "PROXQP_SOLVED":
            return ("h",) + a + (0.0,)
        norm = np.linalg.norm(q.C, axis=1)
        norm = np.where(norm > 0.0, norm, 1.0)
        lo, hi = q.row_lower - shift, q.row_upper - shift
        lo = np.where(lo > -qpm.INFINITY / 2, lo / norm, -qpm.INFINITY)
        hi = np.where(hi < qpm.INFINITY / 2, hi / norm, qpm.INFINITY)
        b = _proxqp(q.H, g, q.C / norm[:, None], lo, hi, q.box_lower, q.box_upper,
                    settings, 20, 1e-8)
        if b[2] == "PROXQP_SOLVED":
            return ("r",) + b + (0.0,)
    s = rti.solver
    soft = qpm.ProxQPSolver(s.n_u // 4, s.n_rows, settings, s.slack_penalty,
                            slack_group=np.argmax(s._group_matrix, axis=1),
                            row_sides=(s._lower, s._upper))
    soft.load(q, soft_next=True)
    r = soft.solve(dx0, hard_first=False)
    i = soft.qp.results.info
    return ("s", int(r.iterations), int(i.iter_ext), r.status.value, int(i.mu_updates),
            float(np.max(r.slack, initial=0.0)))


def measure(sc, kind, dp, overrides):
    c = flightctl.make_controller(kind, sc, **overrides)
    CYCLE["top"] = c.rti.solver
    settings = c.rti.scenario.controller.qp
    cur = {"prep": 0.0, "fb": 0.0}
    feedback, prepare = c.feedback, c.prepare

    def timed_feedback(x, t):
        CYCLE["phase"], CYCLE["final"] = "t", None
        if not cycles:          # the items of `initialize` (initial tube iterations)
            CYCLE["items"] = []
        start = clock()
        u = feedback(x, t)
        cur["fb"] = clock() - start
        return u

    def timed_prepare():
        CYCLE["in_prep"] = True
        start = clock()
        prepare()
        cur["prep"] = clock() - start
        CYCLE["in_prep"] = False

    c.feedback, c.prepare = timed_feedback, timed_prepare
    cycles = []

    def record(t, x, u, ctl):
        # the items since the last record: this cycle's feedback, then the preparation of
        # the next cycle (the controller prepares after its feedback); kept in order, the
        # analysis pairs feedback k with preparation k (the QP it solves)
        items = CYCLE["items"]
        CYCLE["items"] = []
        fin = CYCLE["final"]
        a = ("n", 0, 0, "none", 0, 0.0)
        slack = 0.0
        if fin is not None:
            q, dx0, sol, rti = fin
            a = alone(q, dx0, sol, rti, settings)
            slack = float(np.max(sol.slack, initial=0.0)) if sol.slack is not None else 0.0
        CYCLE["items"] = []     # the alone solve's own (a soft ProxQPSolver's) are not the cycle's
        cycles.append(dict(prep=round(cur["prep"] * 1e3, 4), fb=round(cur["fb"] * 1e3, 4),
                           items=[[i[0], i[1], i[2], i[3], i[4], round(i[5], 4), i[6],
                                   float(f"{i[7]:.3g}")]
                                  for i in items if i[0] != "x"],
                           rel=int(ctl.rti.last_solve_relaxed), slack=slack,
                           alone=list(a)))
        cur["prep"] = 0.0

    res = fly(sc, c, dp=dp, on_cycle=record)
    return dict(kind=kind, dp=dp, success=bool(res.success), reason=res.failure_reason,
                cycles=cycles, r=np.asarray(res.x)[:, :3].round(12).tolist())


def main():
    name, kinds = sys.argv[1], sys.argv[2].split(",")
    dps = parse_dps(sys.argv[3]) if sys.argv[3] != "nominal" else [None]
    overrides = parse_sets(sys.argv[4:])
    sc = flightctl.load_scenario(name)
    for kind in kinds:
        for dp in dps:
            out = measure(sc, kind, dp, overrides)
            out["scenario"] = name
            out["sets"] = sys.argv[4:]
            print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
