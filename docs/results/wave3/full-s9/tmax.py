"""When the maximum deviation happens, over a campaign's grid runs (its series/ folder,
not committed): `python tmax.py CAMPAIGN_DIR`."""

import sys
from pathlib import Path

import numpy as np

runs = sorted(Path(sys.argv[1], "series").glob("*_g*.npz"))
t_max = np.array([float(z["t"][int(np.argmax(z["e"]))]) for z in map(np.load, runs)])
print(f"{len(runs)} grid runs: time of the maximum deviation median {np.median(t_max):.2f} s, "
      f"90th percentile {np.percentile(t_max, 90):.2f} s, latest {t_max.max():.2f} s; "
      f"before 1 s in {100 * np.mean(t_max < 1.0):.1f} % of the runs")
