"""tests/test_coverage.py's estimator-on Monte Carlo (track-A, 2 s, 50 samples) with both
rollout estimators (held: the measure; running: the adaptive closed loop) and settings:
python coverage_both.py '{"estimation.first_sample_feedback": "model", ...}' [samples]
    [held,running] [scenario] [at_s] [seed]"""
import json
import os
import sys

import flightctl
from flightctl.coverage import format_coverage, measure_coverage_estimated

overrides = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
samples = int(sys.argv[2]) if len(sys.argv) > 2 else 50
modes = sys.argv[3].split(",") if len(sys.argv) > 3 else ["held", "running"]
scenario = sys.argv[4] if len(sys.argv) > 4 else "track-A"
at_s = float(sys.argv[5]) if len(sys.argv) > 5 else 2.0
seed = int(sys.argv[6]) if len(sys.argv) > 6 else 0
for mode in modes:
    print(f"{scenario} at {at_s} s seed {seed} {overrides} rollout_estimator={mode} "
          f"(load {os.getloadavg()[0]:.1f})", flush=True)
    r = measure_coverage_estimated(flightctl.load_scenario(scenario), "st-mpc", at_s,
                                   samples=samples, seed=seed, rollout_estimator=mode,
                                   **overrides)
    N = len(r.per_stage)
    print(format_coverage(r))
    print(f"stages 1-{N // 2} worst: {100 * r.per_stage[1:N // 2 + 1].min():.1f} % "
          f"(stage {1 + int(r.per_stage[1:N // 2 + 1].argmin())})")
    print("rho_max", " ".join(f"{v:.3e}" for v in r.rho_max))
    print("deviation_max", " ".join(f"{v:.3e}" for v in r.deviation_max), flush=True)
