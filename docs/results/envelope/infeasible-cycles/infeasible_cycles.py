"""Which cycles of a flight are slow because of infeasibility: QP solves counted per cycle.

Per cycle (thread CPU time, `time.thread_time`, of the controller's feedback and
preparation phases: what the cycle itself computed, not what the other jobs of a loaded
machine took from it) and per ProxQP solve of its feedback phase: which QP (the hard
attempt, the soft QP, the untightened re-solve), its status, outer/inner iterations, CPU.

A cycle *hit infeasibility* when any of: a hard attempt did not end SOLVED (primal
infeasible or max_iter_reached), the soft QP was solved (because the hard attempt failed,
or at once because the previous cycle needed a slack), a slack > SLACK_TOL was needed,
the tightened QP was re-solved untightened. Its *infeasibility cost* is the CPU of the
solves that a cycle whose QP is feasible would not have made: every solve but the last
one, plus the last one's excess over the flight's median solve.

Per flight: median cycle, worst / median (any cycle), worst / median among the cycles
that hit infeasibility and among those that did not, and (median + infeasibility cost of
the worst cycle) / median: the figure of "costs more because of infeasibility".

    python docs/results/envelope/infeasible-cycles/infeasible_cycles.py \
        --scenario aperture --controllers mpc,st-mpc,st-mpc-lqr,zoro --grid 3x3x3x3 \
        --set horizon=25 --set weights.velocity=0.05 --out OUT.jsonl

One JSON line per flight appended to --out (resumable: flights already there are skipped).
--points I,J,..: only these grid indices. --repeat R: fly each flight R times with Python's
garbage collector off during the flight (collected before it) and take per cycle and per
solve the least CPU over the R flights (the flights are the same to 1e-12, so their cycles
and solves align): what the cycle costs itself, without a collection or a page-fault
burst of the process landing in it (single-run outliers of 20-50 ms were such).
--save-states DIR: each flight's true states (DIR/<scenario>-<tag>-<kind>-<i>.npy), to compare
two versions of the code flight by flight (compare_states.py).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time

import numpy as np

import flightctl
from flightctl.campaign.command import apply_sets, parse_sets
from flightctl.campaign.grid import make_points, parse_grid
from flightctl.rti import SLACK_TOL
from sitl.closed_loop import fly


def instrument(controller):
    """Wrap the controller's phases and its solver's solves; returns the per-cycle list."""
    rti = controller.rti
    solver = rti.solver
    cycles: list[dict] = []
    current: dict = {}

    def wrap_outer(fn):
        def solve(dx0, deadline=None, hard_first=True, **kw):
            current["hard_cpu"] = 0.0
            current["hard"] = None
            start = time.thread_time()
            soft_before = solver.soft_solves
            sol = fn(dx0, deadline, hard_first, **kw)
            cpu = time.thread_time() - start
            entry = {"cpu_ms": cpu * 1e3, "status": sol.status.value,
                     "iterations": sol.iterations,
                     "slack": float(sol.slack.max(initial=0.0)) if sol.slack is not None else 0.0,
                     "soft": solver.soft_solves > soft_before, "hard": current["hard"]}
            current.setdefault("solves", []).append(entry)
            return sol
        return solve

    def wrap_hard(fn):
        def solve(dx0, deadline=None, *a, **k):
            start = time.thread_time()
            sol = fn(dx0, deadline, *a, **k)
            current["hard"] = {"cpu_ms": (time.thread_time() - start) * 1e3,
                               "status": sol.status.value, "iterations": sol.iterations,
                               "outer": int(solver.hard.qp.results.info.iter_ext)}
            return sol
        return solve

    solver.solve = wrap_outer(solver.solve)
    if solver.hard is not None:
        solver.hard.solve = wrap_hard(solver.hard.solve)
    feedback, prepare = controller.feedback, controller.prepare

    def timed_feedback(x, t, *a, **k):
        current.clear()
        start = time.thread_time()
        u = feedback(x, t, *a, **k)
        current["feedback_ms"] = (time.thread_time() - start) * 1e3
        current["relaxed"] = bool(rti.last_solve_relaxed)
        return u

    def timed_prepare(*a, **k):
        start = time.thread_time()
        prepare(*a, **k)
        current["prepare_ms"] = (time.thread_time() - start) * 1e3
        cycles.append(dict(current))

    controller.feedback, controller.prepare = timed_feedback, timed_prepare
    return cycles


def hit_infeasibility(cycle: dict) -> bool:
    solves = cycle.get("solves", [])
    return (len(solves) > 1 or cycle.get("relaxed", False)
            or any(s["soft"] or s["slack"] > SLACK_TOL or s["status"] != "solved"
                   or (s["hard"] is not None and s["hard"]["status"] != "solved")
                   for s in solves))


def least_cpu(runs: list[list[dict]]) -> list[dict]:
    """Per cycle and per solve the least CPU over repeated flights of the same flight."""
    first = runs[0]
    if any(len(r) != len(first) for r in runs):
        return first                      # not the same flight: keep the first as it is
    for i, cycle in enumerate(first):
        for key in ("feedback_ms", "prepare_ms"):
            cycle[key] = min(r[i].get(key, 0.0) for r in runs)
        for j, solve in enumerate(cycle.get("solves", [])):
            solve["cpu_ms"] = min(r[i]["solves"][j]["cpu_ms"] for r in runs
                                  if len(r[i].get("solves", [])) == len(cycle["solves"]))
    return first


def summarise(cycles: list[dict]) -> dict:
    cpu = np.array([c.get("feedback_ms", 0.0) + c.get("prepare_ms", 0.0) for c in cycles])
    solve_cpu = np.array([c["solves"][-1]["cpu_ms"] for c in cycles if c.get("solves")])
    infeasible = np.array([hit_infeasibility(c) for c in cycles])
    med = float(np.median(cpu))
    med_solve = float(np.median(solve_cpu)) if solve_cpu.size else 0.0
    extra = np.zeros(len(cycles))
    for i, c in enumerate(cycles):
        if infeasible[i]:
            s = c["solves"]
            extra[i] = sum(e["cpu_ms"] for e in s[:-1]) + max(0.0, s[-1]["cpu_ms"] - med_solve)
    out = {"cycles": len(cycles), "median_cpu_ms": med, "median_solve_ms": med_solve,
           "worst_ratio": float(cpu.max() / med),
           "n_infeasible": int(infeasible.sum()),
           "worst_infeasible_ratio": (float(cpu[infeasible].max() / med)
                                      if infeasible.any() else None),
           "worst_feasible_ratio": (float(cpu[~infeasible].max() / med)
                                    if (~infeasible).any() else None),
           "worst_infeasibility_cost_ratio": float((med + extra.max()) / med),
           "n_hard_failed": int(sum(1 for c in cycles for s in c.get("solves", [])
                                    if s["hard"] is not None and s["hard"]["status"] != "solved")),
           "n_soft": int(sum(1 for c in cycles for s in c.get("solves", []) if s["soft"])),
           "n_resolved": int(sum(1 for c in cycles if len(c.get("solves", [])) > 1)),
           "statuses": sorted({s["status"] for c in cycles for s in c.get("solves", [])}),
           "hard_statuses": sorted({s["hard"]["status"] for c in cycles for s in c.get("solves", [])
                                    if s["hard"] is not None}),
           "max_iterations": int(max((s["iterations"] for c in cycles for s in c.get("solves", [])),
                                     default=0))}
    if infeasible.any():
        worst = int(np.argmax(np.where(infeasible, cpu, -1.0)))
        out["worst_infeasible_cycle"] = {"index": worst, **cycles[worst]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--controllers", default="mpc,st-mpc,st-mpc-lqr,zoro")
    ap.add_argument("--grid", default="3x3x3x3")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--tag", default="")
    ap.add_argument("--out", required=True)
    ap.add_argument("--save-states", default=None)
    ap.add_argument("--points", default=None)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    sets = parse_sets(args.set)
    sc = apply_sets(flightctl.load_scenario(args.scenario), sets)
    points = make_points(np.array(sc.controller.param_deviation_max), parse_grid(args.grid))
    done = set()
    if os.path.exists(args.out):
        with open(args.out) as fh:
            done = {(r["scenario"], r["tag"], r["controller"], r["index"])
                    for r in map(json.loads, fh)}
    for kind in args.controllers.split(","):
        for i, dp in enumerate(points):
            if (args.scenario, args.tag, kind, i) in done:
                continue
            if args.points is not None and str(i) not in args.points.split(","):
                continue
            runs = []
            for _ in range(args.repeat):
                c = flightctl.make_controller(kind, sc)
                cycles = instrument(c)
                if args.repeat > 1:
                    gc.collect()
                    gc.disable()
                res = fly(sc, c, dp=dp)
                gc.enable()
                runs.append(cycles)
            cycles = least_cpu(runs)
            row = {"scenario": args.scenario, "tag": args.tag, "sets": sets, "controller": kind,
                   "index": i, "dp": [float(v) for v in dp], "success": bool(res.success),
                   "reason": res.failure_reason, "load": os.getloadavg()[0],
                   **summarise(cycles)}
            if args.save_states:
                os.makedirs(args.save_states, exist_ok=True)
                name = f"{args.scenario}-{args.tag}-{kind}-{i}.npy"
                np.save(os.path.join(args.save_states, name), np.asarray(res.x))
            with open(args.out, "a") as fh:
                fh.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
