"""Per-cycle cost of the cycles whose soft rows needed a slack, against the flight's median.

Usage: python docs/results/envelope/cycle_cost.py SCENARIO KIND RUNS_CSV RUNS
(RUNS_CSV: a campaign table to take the runs' dp from,
 e.g. docs/results/aperture-N25-Qv0.02/runs.csv)
"""

import csv
import sys

import numpy as np

import flightctl
from sitl.closed_loop import fly


def main(scenario: str, kind: str, table: str, runs: list[str]) -> None:
    sc = flightctl.load_scenario(scenario)
    with open(table) as fh:
        old = {r["run"]: r for r in csv.DictReader(fh) if r["controller"] == kind}
    for run in runs:
        dp = [float(old[run][k]) for k in ("gx", "gy", "gz", "mp")]
        rec = []

        def record(t, x, u, c, rec=rec):
            p = c.prediction
            slack = float(p.slack.max()) if p.slack is not None and len(p.slack) else 0.0
            rec.append((c.times.feedback, c.times.feedback + c.times.preparation,
                        p.qp_iterations, slack, c.rti.last_solve_relaxed))

        res = fly(sc, flightctl.make_controller(kind, sc), dp=dp, on_cycle=record)
        a = np.array(rec)
        hard = (a[:, 3] > 1e-7) | (a[:, 4] > 0)       # slack or untightened re-solve
        med_cycle, med_it = np.median(a[:, 1]), np.median(a[:, 2])
        worst = a[hard, 1].max() if hard.any() else float("nan")
        worst_it = a[hard, 2].max() if hard.any() else float("nan")
        print(f"{run}: success {res.success} {res.failure_reason or ''}; {len(a)} cycles, "
              f"{int(hard.sum())} with a slack or a re-solve; QP iterations median "
              f"{med_it:.0f}, max there {worst_it:.0f}, max overall {a[:, 2].max():.0f}; "
              f"cycle median {med_cycle:.2f} ms, max there {worst:.2f} "
              f"({worst / med_cycle:.2f}x), max overall {a[:, 1].max():.2f} "
              f"({a[:, 1].max() / med_cycle:.2f}x)", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].split(","))
