"""Coverage of the shrinking-W tubes (tests/test_coverage.py with the estimator on, 50
samples) with and without the initial tube iterations: at 2 s (the test's case) and at
0.02 s (the second cycle, the plan the start-up decides). One block per case into
coverage.txt.

Run:  nice -n 19 python docs/results/estimation/initial-tubes/coverage.py
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[3]))

from flightctl import load_scenario  # noqa: E402
from flightctl.coverage import format_coverage, measure_coverage_estimated  # noqa: E402

OUT = HERE / "coverage.txt"

if __name__ == "__main__":
    scenario = load_scenario("track-A")
    for at_s in (2.0, 0.02):
        for iterations in (2, 0):
            # "running": the measure coverage.txt was made with (before s14-pair's "held")
            r = measure_coverage_estimated(scenario, "st-mpc", at_s, samples=50,
                                           rollout_estimator="running",
                                           initial_tube_iterations=iterations)
            with OUT.open("a") as f:
                f.write(f"initial_tube_iterations={iterations} (load {os.getloadavg()[0]:.1f})\n"
                        + format_coverage(r) + "\n\n")
            print(at_s, iterations, r.head, flush=True)
