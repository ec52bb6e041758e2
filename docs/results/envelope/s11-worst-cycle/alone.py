"""Per cycle: its CPU, every ProxQP solve in it (kind, iterations, CPU), and the cost of the
QP the cycle finally used, solved *alone* from the same warm start (du = 0, cold duals), so
that the cost "because of infeasibility" can be told apart from the cost of the QP itself.

Runs with whatever `flightctl` is on PYTHONPATH (base or branch; it wraps only
`ProxQPSolver.solve` and `RTI.solve`, which both have). Per flight one JSON line with the
fields of certificate-reuse/cycle_work.py (cpu_ms, iterations, solves, soft, relaxed, r; so
s10-first-cycle/summarise.py reads it) and per cycle:

- solve_ms: CPU of all ProxQP solves of the cycle (hard attempts, soft QPs, re-solves);
- final_ms / final_it: CPU and iterations of the cycle's last solve as it ran in flight;
- alone_ms / alone_it / alone_status: the final QP (the hard QP with the bounds the cycle
  ended with: tightened, or untightened after a re-solve) solved by a fresh dense ProxQP
  with the controller's settings (eps_abs, max_iter, max_iter_in; its own equilibration),
  from du = 0 and zero duals, outside the cycle's timing (least of 2 runs). Where that
  hard QP is infeasible (the cycle's solution needed a slack) or the alone solve fails,
  the same QP with its rows scaled (what `qp.retry_declared_infeasible` solves, timed
  without the load; alone_status 'retry:...'), and where that fails too, or the hard QP is
  infeasible (the cycle's solution needed a slack), the soft QP alone (a fresh
  ProxQPSolver, hard_first False; 'soft:...').

With FAILED=path.npz, every failed hard attempt (not a deadline) is saved with its QP
(H, g, C, row bounds shifted by dx0, box), its status, iterations and last iterate, and
whether its cycle's final solution had zero slack (a false declaration if the LP agrees):
input of `false_declarations.py`.

Usage: [FAILED=out.npz] python alone.py SCENARIO KINDS DPS [KEY=VALUE ...]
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

CYCLE = {"solves": [], "depth": 0}
FAILED = []
_psolve = qpm.ProxQPSolver.solve
_rsolve = rtim.RTI.solve


def _counted(self, dx0, deadline=None, hard_first=True, certify_slack=None):
    soft_before = self.soft_solves
    n_before = len(CYCLE["solves"])
    start = time.process_time()
    sol = _psolve(self, dx0, deadline, hard_first=hard_first, certify_slack=certify_slack)
    cpu = (time.process_time() - start) * 1e3
    if self.hard is None:            # a leaf ProxQP solve (hard rows)
        CYCLE["solves"].append(("hard", sol.iterations, cpu, sol.status.value))
        if (not sol.status.ok and sol.status is not qpm.SolveStatus.DEADLINE and self.n_rows
                and os.environ.get("FAILED")):
            p = self.problem
            shift = p.C_x0 @ dx0
            FAILED.append(dict(H=p.H.copy(), g=p.g + p.G_x0 @ dx0, C=p.C.copy(),
                               lo=p.row_lower - shift, hi=p.row_upper - shift,
                               bl=p.box_lower.copy(), bu=p.box_upper.copy(),
                               x=np.array(self.qp.results.x), status=sol.status.value,
                               it=sol.iterations))
    elif self.soft_solves > soft_before:  # the soft QP itself was solved
        inner = sum(s[2] for s in CYCLE["solves"][n_before:])
        inner_it = sum(s[1] for s in CYCLE["solves"][n_before:])
        CYCLE["solves"].append(("soft", sol.iterations - inner_it, cpu - inner,
                                sol.status.value))
    return sol


def _rti_solve(self, x_hat, deadline=None):
    out = _rsolve(self, x_hat, deadline)
    sol, _, dx0 = out
    CYCLE["final"] = (self.prepared.condensed, dx0.copy(), sol, self)
    return out


qpm.ProxQPSolver.solve = _counted
rtim.RTI.solve = _rti_solve


def _proxqp(H, g, C, lo, hi, bl, bu, settings, max_iter, eps_primal_inf=None):
    """(CPU ms of the solve, iterations, status name) of a fresh dense ProxQP from du = 0."""
    qp = proxsuite.proxqp.dense.QP(len(g), 0, C.shape[0], True)
    qp.settings.eps_abs = settings.eps_abs
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = max_iter
    qp.settings.max_iter_in = settings.max_iter_in
    qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
    if eps_primal_inf is not None:
        qp.settings.eps_primal_inf = eps_primal_inf
    qp.init(H, g, None, None, C, lo, hi, bl, bu)
    start = time.process_time()
    qp.solve(np.zeros(len(g)), None, None)
    cpu = (time.process_time() - start) * 1e3
    return cpu, int(qp.results.info.iter), str(qp.results.info.status).split(".")[-1]


def alone(q, dx0, sol, rti, settings):
    """(CPU ms, iterations, status) of the cycle's final QP solved alone."""
    g = q.g + q.G_x0 @ dx0
    shift = q.C_x0 @ dx0
    needed_slack = sol.slack is not None and float(np.max(sol.slack, initial=0.0)) > rtim.SLACK_TOL
    best = None
    if not needed_slack:
        for _ in range(2):
            cand = _proxqp(q.H, g, q.C, q.row_lower - shift, q.row_upper - shift, q.box_lower,
                           q.box_upper, settings, settings.max_iter)
            if best is None or cand[0] < best[0]:
                best = cand
        if best[2] == "PROXQP_SOLVED":
            return best
        # declared infeasible (or capped) alone too: the row-scaled retry alone
        # (`qp.retry_declared_infeasible`'s solver), its own cost only
        norm = np.linalg.norm(q.C, axis=1)
        norm = np.where(norm > 0.0, norm, 1.0)
        lo, hi = q.row_lower - shift, q.row_upper - shift
        lo = np.where(lo > -qpm.INFINITY / 2, lo / norm, -qpm.INFINITY)
        hi = np.where(hi < qpm.INFINITY / 2, hi / norm, qpm.INFINITY)
        for _ in range(2):
            cand = _proxqp(q.H, g, q.C / norm[:, None], lo, hi, q.box_lower, q.box_upper,
                           settings, 20, 1e-8)
            if cand[2] == "PROXQP_SOLVED":
                return (cand[0], cand[1], "retry:solved:hard " + best[2])
    s = rti.solver
    hard = "" if best is None else ":hard " + best[2]
    best = None
    for _ in range(2):
        soft = qpm.ProxQPSolver(s.n_u // 4, s.n_rows, settings, s.slack_penalty,
                                slack_group=np.argmax(s._group_matrix, axis=1),
                                row_sides=(s._lower, s._upper))
        soft.load(q, soft_next=True)
        start = time.process_time()
        r = soft.solve(dx0, hard_first=False)
        cpu = (time.process_time() - start) * 1e3
        cand = (cpu, r.iterations, "soft:" + r.status.value + hard)
        if best is None or cpu < best[0]:
            best = cand
    return best


def measure(sc, kind, dp, overrides):
    c = flightctl.make_controller(kind, sc, **overrides)
    solver = c.rti.solver
    settings = c.rti.scenario.controller.qp
    cur = {"t": 0.0}
    feedback, prepare = c.feedback, c.prepare

    def timed_feedback(x, t):
        CYCLE["solves"], CYCLE["final"] = [], None
        cur["soft"] = solver.soft_solves
        start = time.process_time()
        u = feedback(x, t)
        cur["t"] = time.process_time() - start
        return u

    def timed_prepare():
        start = time.process_time()
        prepare()
        cur["t"] += time.process_time() - start

    c.feedback, c.prepare = timed_feedback, timed_prepare
    rec = []
    n_failed = len(FAILED)

    def record(t, x, u, ctl):
        solves = list(CYCLE["solves"])
        fin = CYCLE["final"]
        a = (0.0, 0, "none")
        slack0 = True
        if fin is not None and solves:
            q, dx0, sol, rti = fin
            a = alone(q, dx0, sol, rti, settings)
            slack0 = not (sol.slack is not None
                          and float(np.max(sol.slack, initial=0.0)) > rtim.SLACK_TOL)
        for f in FAILED[n_failed:]:
            f.setdefault("slack0", slack0)
            f.setdefault("kind", kind)
            f.setdefault("cycle", len(rec))
        rec.append(dict(cpu=cur["t"] * 1e3, it=sum(s[1] for s in solves), n=len(solves),
                        soft=int(solver.soft_solves > cur["soft"]),
                        rel=int(ctl.rti.last_solve_relaxed),
                        solve_ms=sum(s[2] for s in solves),
                        final_ms=solves[-1][2] if solves else 0.0,
                        final_it=solves[-1][1] if solves else 0,
                        kinds="".join(s[0][0] for s in solves), alone=a))

    res = fly(sc, c, dp=dp, on_cycle=record)
    col = lambda k: [r[k] for r in rec]  # noqa: E731
    return dict(kind=kind, dp=dp, success=bool(res.success), reason=res.failure_reason,
                cpu_ms=np.round(col("cpu"), 4).tolist(), iterations=col("it"),
                solves=col("n"), soft=col("soft"), relaxed=col("rel"),
                solve_ms=np.round(col("solve_ms"), 4).tolist(),
                final_ms=np.round(col("final_ms"), 4).tolist(), final_it=col("final_it"),
                solve_kinds=col("kinds"),
                alone_ms=[round(r["alone"][0], 4) for r in rec],
                alone_it=[r["alone"][1] for r in rec],
                alone_status=[r["alone"][2] for r in rec],
                r=np.asarray(res.x)[:, :3].round(12).tolist())


def main():
    name, kinds = sys.argv[1], sys.argv[2].split(",")
    dps = parse_dps(sys.argv[3])
    overrides = parse_sets(sys.argv[4:])
    sc = flightctl.load_scenario(name)
    for kind in kinds:
        for dp in dps:
            out = measure(sc, kind, dp, overrides)
            out["scenario"] = name
            print(json.dumps(out), flush=True)
    if os.environ.get("FAILED"):
        keys = FAILED[0].keys() if FAILED else []
        np.savez_compressed(os.environ["FAILED"], **{
            f"{k}_{i}": np.asarray(f[k]) for i, f in enumerate(FAILED) for k in keys})


if __name__ == "__main__":
    main()
