"""Max and RMS position deviation of a `flightctl sitl --log` plant log from the scenario's
reference: python deviation.py SCENARIO LOG.jsonl [...]"""
import json
import sys

import numpy as np

from flightctl.scenario import load_scenario

scenario = load_scenario(sys.argv[1])
for path in sys.argv[2:]:
    rows = [row for row in map(json.loads, open(path)) if "t" in row]   # not the summary
    t = np.array([r["t"] for r in rows])
    r = np.array([r["x"][:3] for r in rows])
    ref = scenario.reference(t)[0]
    dev = np.linalg.norm(r - ref, axis=1)
    print(f"{path}: max {dev.max():.4f} m, RMSE {np.sqrt(np.mean(dev**2)):.4f} m, samples {len(t)}")
