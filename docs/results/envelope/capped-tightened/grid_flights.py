"""Coarse campaign grid, one version of the code, with the cycles that drop their tubes.

Flies what `flightctl campaign` flies (its `run_flight`: the nominal run, then each grid
point; the campaign's runs.csv row) and adds per flight, from the controller itself:
`relaxed` (cycles whose tightened QP was re-solved untightened, `diagnostics.relaxed_solves`),
`capped` (hard-first attempts that ended max_iter_reached), `capped_kept` (cycles whose
hard tightened attempt reached its cap and whose solution was kept tightened: new path),
`soft` (soft QP solves). One JSON line per flight appended to --out (resumable); each
flight's positions r in --states DIR (to compare two versions flight by flight).

    PYTHONPATH=<tree> python grid_flights.py --scenario S --controllers mpc,st-mpc,... \
        --grid 3x3x1x3 --out OUT.jsonl --states DIR
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

import flightctl
import flightctl.controllers as controllers_module
from flightctl.campaign.command import apply_sets, parse_sets
from flightctl.campaign.execution import plan
from flightctl.campaign.grid import parse_grid
from flightctl.campaign.tasks import run_flight
from flightctl.qp import SolveStatus

_made: list = []
_make = controllers_module.make_controller


def _recording_make(kind, scenario, *a, **k):
    c = _make(kind, scenario, *a, **k)
    counts = {"capped": 0, "capped_kept": 0}
    rti = c.rti
    solver = rti.solver
    if solver.hard is not None:
        hard_solve, rti_solve = solver.hard.solve, rti.solve
        cycle = {"capped": False, "first": True}

        def hard(dx0, deadline=None):
            sol = hard_solve(dx0, deadline)
            if sol.status is SolveStatus.MAX_ITER:
                counts["capped"] += 1
                cycle["capped"] = cycle["first"]
            cycle["first"] = False
            return sol

        def solve(x_hat, deadline=None):
            cycle["capped"], cycle["first"] = False, True
            out = rti_solve(x_hat, deadline)
            tightened = bool(np.any(rti.prepared.rho_u > 0) or np.any(rti.prepared.rows.rho > 0))
            counts["capped_kept"] += cycle["capped"] and out[0].status.ok and tightened
            return out

        solver.hard.solve, rti.solve = hard, solve
    _made.append((c, counts))
    return c


controllers_module.make_controller = _recording_make


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--controllers", default="mpc,st-mpc,st-mpc-lqr,zoro")
    ap.add_argument("--grid", default="3x3x1x3")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--tag", default="")
    ap.add_argument("--out", required=True)
    ap.add_argument("--states", required=True)
    args = ap.parse_args()
    sets = parse_sets(args.set)
    sc = apply_sets(flightctl.load_scenario(args.scenario), sets)
    done = set()
    if os.path.exists(args.out):
        with open(args.out) as fh:
            done = {(r["scenario"], r["tag"], r["controller"], r["index"])
                    for r in map(json.loads, fh)}
    os.makedirs(args.states, exist_ok=True)
    specs = plan(args.controllers.split(","), np.array(sc.controller.param_deviation_max),
                 parse_grid(args.grid))
    for kind, (nominal, rest) in specs.items():
        r_nom = None
        for spec in [nominal, *[s for s in rest if s.index >= 0]]:
            name = f"{args.scenario}{args.tag}-{kind}-{spec.index}"
            key = (args.scenario, args.tag, kind, spec.index)
            if key in done:
                if spec.index == -1:
                    r_nom = np.load(os.path.join(args.states, name + ".npy"))
                continue
            out = run_flight(sc, spec, r_nom)
            c, counts = _made[-1]
            r = np.asarray(out["series"]["r"])
            np.save(os.path.join(args.states, name + ".npy"), r)
            np.save(os.path.join(args.states, name + "-u.npy"), np.asarray(out["series"]["u"]))
            if spec.index == -1:
                r_nom = r
            row = {"scenario": args.scenario, "tag": args.tag, "controller": kind,
                   "index": spec.index, "load": os.getloadavg()[0],
                   "relaxed": int(c.diagnostics.relaxed_solves),
                   "slack_cycles": int(c.diagnostics.slack_cycles),
                   "soft": int(c.rti.solver.soft_solves), **counts,
                   **{k: (v if not isinstance(v, np.generic) else v.item())
                      for k, v in out["row"].items() if k not in ("worker", "wall_s")}}
            with open(args.out, "a") as fh:
                fh.write(json.dumps(row, default=float) + "\n")


if __name__ == "__main__":
    main()
