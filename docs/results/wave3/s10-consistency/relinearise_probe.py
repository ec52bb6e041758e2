"""Diagnostic: is the noisy start transient's overconfidence the per-sample linearisation
(then relinearising every sample to convergence helps) or the information of earlier
samples, fixed at their old linearisation points (then it does not)? The joint filter with
RELINEARISE_BOX = 0 (every Gauss-Newton iteration taken, up to `iterations` = 8) and with
`iterations` 1 (the plain EKF), on tests/test_estimation_closed_loop.py's full-prior
flights (same seeds).

    PYTHONPATH=<tree>:<tree>/tests python relinearise_probe.py
"""

import numpy as np
from test_estimation_closed_loop import CYCLES, _band, _flights

from flightctl import joint_estimation

lo, hi = _band()
print(f"band [{lo:.2f}, {hi:.2f}]")
for label, box in (("default RELINEARISE_BOX 1e-3", None), ("RELINEARISE_BOX 0", 0.0)):
    if box is not None:
        joint_estimation.RELINEARISE_BOX = box
        joint_estimation._compiled.cache_clear()
    nees, c = _flights(noise=True, prior_std_factor=1.0, truncate_std=1.0, seed=1)
    w = nees[:, CYCLES]
    print(f"{label}: mean NEES 1..25 {w.mean():.3f}, outside c P {np.mean(w > c):.3f}, "
          f"per flight {np.round(w.mean(axis=1), 1).tolist()}", flush=True)
