"""tests/test_coverage.py's estimator-on Monte Carlo (track-A, 2 s, 50 samples) with
settings: python coverage_estimated.py '{"estimation.first_sample_feedback": "model"}'"""
import json
import sys

import flightctl
from flightctl.coverage import format_coverage, measure_coverage_estimated

overrides = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
r = measure_coverage_estimated(flightctl.load_scenario("track-A"), "st-mpc", 2.0,
                               samples=int(sys.argv[2]) if len(sys.argv) > 2 else 50,
                               rollout_estimator="running",   # the measure of its outputs
                               **overrides)
print(overrides)
print(format_coverage(r))
print("rho_max", r.rho_max[:13].tolist())
print("deviation_max", r.deviation_max[:13].tolist())
