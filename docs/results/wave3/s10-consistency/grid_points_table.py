"""Per grid point: the full NEES in windows and how often p lies outside c P (c =
chi^2_4(0.99)), from nees_closed_loop.py's lines (run_grid_points.sh).

    python grid_points_table.py IN.jsonl > grid_points.md
"""

import json
import sys

import numpy as np
from scipy.stats import chi2

C_99 = chi2.ppf(0.99, 4)
WINDOWS = ((1, 2), (1, 26), (26, 150), (150, None))

print("| scenario | point | dp | estimates | NEES cycle 1 | cycles 1-25 | 26-150 | 150-end "
      "| p outside c P, cycles 1-25 |")
print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
for line in open(sys.argv[1]):
    r = json.loads(line)
    nees = np.array(r["nees"])
    cells = [f"{nees[a:b].mean():.3g}" for a, b in WINDOWS]
    print(f"| {r['scenario']} | {r['point']} | {[round(v, 3) for v in r['dp']]} | "
          f"{'noise' if r['noise'] else 'exact'} | {' | '.join(cells)} | "
          f"{np.mean(nees[1:26] > C_99):.2f} |")
