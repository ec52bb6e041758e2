"""Worst cycle of a flight against its median, by what the feedback phase had to do.

Per cycle: the cycle time (feedback + preparation, the controller's own timers), whether the
hard-first QP failed (and the soft QP was solved), whether a slack was needed and the QP was
re-solved untightened. Prints per flight the median cycle, the worst cycle of each kind and
their ratio to the median; CPU time per cycle (time.process_time around the controller's
two phases) beside the wall time, since on a shared machine the wall time of one cycle
also measures the other jobs.

Usage: python docs/results/envelope/worst_cycle.py SCENARIO KINDS [DPS] [KEY=VALUE ...]
DPS: "gx,gy,gz,mp" for one flight, "a;b;..." for several, or "RUNS_CSV@STEP" for every
STEP-th run (and the nominal one) of a campaign table. e.g.
  python docs/results/envelope/worst_cycle.py aperture mpc,st-mpc,zoro \
      0.02,-0.02,0,0.05 horizon=25 weights.velocity=0.05
Set WORST_CYCLE_SAVE=DIR to save each flight's true states (DIR/<kind>-<i>.npy), to check
that two versions of the code fly the same.
"""

import csv
import os
import sys
import time

import numpy as np

import flightctl
from flightctl.campaign.command import parse_sets
from sitl.closed_loop import fly


def measure(sc, kind: str, dp, overrides: dict) -> dict:
    c = flightctl.make_controller(kind, sc, **overrides)
    solver = c.rti.solver
    cpu = {"t": 0.0, "soft": 0}
    feedback, prepare = c.feedback, c.prepare

    def timed_feedback(x, t):
        cpu["soft"] = solver.soft_solves
        start = time.process_time()
        u = feedback(x, t)
        cpu["t"] = time.process_time() - start
        return u

    def timed_prepare():
        start = time.process_time()
        prepare()
        cpu["t"] += time.process_time() - start

    c.feedback, c.prepare = timed_feedback, timed_prepare
    rec = []

    def record(t, x, u, ctl):
        rec.append((ctl.times.feedback + ctl.times.preparation, cpu["t"] * 1e3,
                    solver.soft_solves > cpu["soft"], ctl.rti.last_solve_relaxed,
                    ctl.prediction.qp_iterations))

    res = fly(sc, c, dp=dp, on_cycle=record)
    a = np.array(rec, dtype=float)
    out_dir = os.environ.get("WORST_CYCLE_SAVE")
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        np.save(os.path.join(out_dir, f"{kind}-{measure.flight}.npy"), np.asarray(res.x))
    measure.flight += 1
    out = {"success": res.success, "reason": res.failure_reason, "cycles": len(a)}
    for col, name in ((0, "wall"), (1, "cpu")):
        med = np.median(a[:, col])
        out[name] = (med, a[:, col].max() / med,
                     (a[a[:, 2] > 0, col].max() / med) if np.any(a[:, 2] > 0) else float("nan"),
                     (a[a[:, 3] > 0, col].max() / med) if np.any(a[:, 3] > 0) else float("nan"))
    out["n_hard_failed"] = int(np.count_nonzero(a[:, 2]))
    out["n_relaxed"] = int(np.count_nonzero(a[:, 3]))
    out["iterations_max"] = int(a[:, 4].max())
    return out


measure.flight = 0


def parse_dps(text: str) -> list:
    if "@" in text:
        table, step = text.rsplit("@", 1)
        with open(table) as fh:
            runs = [r for r in csv.DictReader(fh) if r["controller"] == "mpc"]
        chosen = [r for r in runs if r["run"] == "nominal" or int(r["index"]) % int(step) == 0]
        return [[float(r[k]) for k in ("gx", "gy", "gz", "mp")] for r in chosen]
    return [[float(v) for v in one.split(",")] for one in text.split(";")]


def main() -> None:
    name, kinds = sys.argv[1], sys.argv[2].split(",")
    rest = sys.argv[3:]
    dps = [None]
    if rest and "=" not in rest[0]:
        dps = parse_dps(rest.pop(0))
    overrides = parse_sets(rest)
    sc = flightctl.load_scenario(name)
    worst = {}
    for kind, dp in ((k, d) for k in kinds for d in dps):
        m = measure(sc, kind, dp, overrides)
        w, c = m["wall"], m["cpu"]
        print(f"{name} {kind} dp={dp} {overrides}: success {m['success']} {m['reason'] or ''}"
              f"; {m['cycles']} cycles, {m['n_hard_failed']} with a soft QP solve, "
              f"{m['n_relaxed']} re-solved untightened, max QP iterations "
              f"{m['iterations_max']}; median cycle wall {w[0]:.2f} ms / cpu {c[0]:.2f} ms; "
              f"worst/median wall {w[1]:.2f} (soft {w[2]:.2f}, re-solved {w[3]:.2f}), "
              f"cpu {c[1]:.2f} (soft {c[2]:.2f}, re-solved {c[3]:.2f})", flush=True)
        soft = [v for v in (w[2], w[3]) if v == v]
        worst[kind] = max(worst.get(kind, 0.0), max(soft, default=0.0))
    for kind, ratio in worst.items():
        print(f"{kind}: worst cycle that needed the soft QP / its flight's median, wall: "
              f"{ratio:.2f} over {len(dps)} flights", flush=True)


if __name__ == "__main__":
    main()
