"""`qp.soft_max_iter_in` (default 20, as max_iter_in; issue 11 §3, the worst cycle "because of
infeasibility": docs/results/envelope/s13-worst-cycle): the soft QP's own ProxQP limit of inner
iterations per outer one.

The recorded QP (tests/data/deep_slack_soft_qp.npz, by
docs/results/envelope/s13-worst-cycle/record_deep_slack.py) is a soft QP of MPC's failing dive
flight at dp = (0.04, 0, -0.02, 0.06) that needs a slack of 0.74 and took 267 ProxQP
iterations in flight (the cycle with the worst excess of the dive's sample, 1.95x the
median). Judged against quadprog's solution of the same soft QP.
"""

from __future__ import annotations

import os

import numpy as np
from test_infeasible_cycles import _soft_by_quadprog as soft_by_quadprog
from test_scaled_hard_attempt import _recorded as recorded_qp

from flightctl.config import QPSettings
from flightctl.qp import ProxQPSolver, SolveStatus

DATA = os.path.join(os.path.dirname(__file__), "data", "deep_slack_soft_qp.npz")


def _recorded():
    return recorded_qp(DATA)


def _soft(inner: int):
    q, d = _recorded()
    settings = QPSettings(eps_abs=float(d["eps_abs"]), max_iter=int(d["max_iter"]),
                          soft_max_iter_in=inner)
    s = ProxQPSolver(q.H.shape[0] // 4, q.C.shape[0], settings, float(d["slack_penalty"]),
                     slack_group=d["group"], row_sides=(d["has_lower"], d["has_upper"]))
    s.load(q, soft_next=True)
    sol = s.solve(np.zeros(13), hard_first=False)
    return s, sol


def _soft_by_quadprog():
    """The same soft QP by Goldfarb-Idnani (test_infeasible_cycles' reference): (du, s)."""
    q, d = _recorded()
    return soft_by_quadprog(q, np.zeros(13), d["group"], d["has_lower"], d["has_upper"],
                            float(d["slack_penalty"]))


def test_the_deep_slack_soft_qp_takes_fewer_iterations_with_50_inner_and_the_same_solution():
    """20 inner iterations per outer one (the default): > 150 ProxQP iterations; 50: fewer than
    half of them. Both solutions are quadprog's: the slack to 1e-7, du to 1e-6. The hard
    attempt's solver keeps max_iter_in."""
    ref_du, ref_s = _soft_by_quadprog()
    assert ref_s.max() > 0.5
    old, sol_old = _soft(20)
    new, sol_new = _soft(50)
    assert new.hard.qp.settings.max_iter_in == QPSettings().max_iter_in
    assert new.qp.settings.max_iter_in == 50
    it_old, it_new = old.qp.results.info.iter, new.qp.results.info.iter
    assert it_old > 150 and 2 * it_new < it_old
    for sol in (sol_old, sol_new):
        assert sol.status is SolveStatus.SOLVED
        assert np.abs(sol.slack - ref_s).max() < 1e-7
        assert np.abs(sol.du - ref_du).max() < 1e-6
