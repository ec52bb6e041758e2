"""One solve of the recorded deep-slack soft QP (tests/data/deep_slack_soft_qp.npz) with
`qp.soft_max_iter_in` = INNER (or none: everything but the solve), for callgrind:
    valgrind --tool=callgrind python callgrind_soft.py {none,20,50}
the solve's instructions = the run's total less the `none` run's. (PYTHONPATH = the tree.)"""
import os
import sys

import numpy as np

TESTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "..", "tests")
sys.path.insert(0, TESTS)
from test_soft_max_iter_in import _recorded, _soft  # noqa: E402

_recorded()
if sys.argv[1] != "none":
    s, sol = _soft(int(sys.argv[1]))
    print("iterations", s.qp.results.info.iter, "slack", float(np.max(sol.slack)))
