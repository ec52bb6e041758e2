"""The slow test's flights (tests/test_estimation_closed_loop.py: track-B's first 0.52 s,
20 flights, full prior, its noise seeds) with several starts: mean NEES and p outside c P
over its cycles.  PYTHONPATH=$PWD:$PWD/tests python test_flights_probe.py"""
import numpy as np
from test_estimation_closed_loop import CYCLES, _band, _flights

for settings in ({"mhe_start_samples": 0}, {"mhe_start_samples": 3, "mhe_cycle_steps": 2},
                 {"mhe_start_samples": 5, "mhe_cycle_steps": 2},
                 {"mhe_start_samples": 10, "mhe_cycle_steps": 2},
                 {"mhe_start_samples": 25}):
    nees, c = _flights(noise=True, prior_std_factor=1.0, truncate_std=1.0, seed=1, **settings)
    w = nees[:, CYCLES]
    print(settings, f"mean NEES {w.mean():.2f} band {_band().round(2)} outside c P "
          f"{np.mean(w > c):.3f}", "per flight outside:", (w > c).sum(axis=1).tolist(),
          flush=True)
