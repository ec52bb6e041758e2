"""Instructions of the feedback solve, product against closest-feasible (compare.py's
methods), on the five QPs of data/callgrind_qps.npz: the VM's CPU times vary 6x for the same
solve under load (a soft QP of 42 iterations: 6.3-38.6 ms), instruction counts do not.
Each method: loaded (the preparation phase) and solved once uncounted, loaded again, then
the solve between two calls of time.thread_time_ns, where callgrind dumps its counters:
    valgrind --tool=callgrind --dump-before=time_thread_time_ns \\
        --callgrind-out-file=/tmp/cg.out python callgrind_one.py > data/callgrind_order.txt
    python callgrind_table.py /tmp/cg.out data/callgrind_order.txt > data/callgrind.txt
(cwd = the tree, PYTHONPATH = the tree.) Prints which dump is which."""
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from compare import Closest, W, condensed  # noqa: E402

from flightctl.config import QPSettings  # noqa: E402
from flightctl.qp import ProxQPSolver  # noqa: E402

# the product's solver settings of s13's candidate as flown by harvest_all.sh
SETTINGS = QPSettings(soft_max_iter_in=50, scaled_hard_attempt=True,
                      hard_attempt_after_slack=True, untightened_soft_after_slack=True)
d = np.load(os.path.join(os.path.dirname(os.path.abspath(__file__)), "data",
                         "callgrind_qps.npz"))
time.thread_time_ns()       # dump 1: everything before
dump = 2                    # the dump that the next marker writes
for n in range(5):
    p = f"q{n}_"
    q = condensed(*[d[p + k] for k in ("H", "g", "C", "lo", "hi", "bl", "bu")])
    n_u, m = len(q.g), len(q.row_lower)
    hard_first = bool(d[p + "hard_first"])
    its = (float(d[p + "eps_abs"]), int(d[p + "max_iter"]), int(d[p + "max_iter_in"]))
    prod = ProxQPSolver(n_u // 4, m, SETTINGS, float(d[p + "slack_penalty"]), d[p + "group"],
                        (d[p + "has_lower"], d[p + "has_upper"]))
    solvers = {"closest": Closest(n_u, m, *its), "closest_rows": Closest(n_u, m, *its,
                                                                         rows_weight=W)}
    for name in ("product", "closest", "closest_rows"):
        for counted in (False, True):
            if name == "product":
                prod.load(q, soft_next=not hard_first)
            else:
                solvers[name].load(q)
            if counted:
                time.thread_time_ns()
                dump += 1
            if name == "product":
                sol = prod.solve(np.zeros(13), hard_first=hard_first)
                it, status = sol.iterations, sol.status.value
            else:
                _, status, it, _ = solvers[name].solve()
            if counted:
                time.thread_time_ns()
                print(f"dump {dump}: q{n} ({d[p + 'source']}) {name} {status} {it} iterations",
                      flush=True)
                dump += 1
