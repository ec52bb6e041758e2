"""Issue 11 §3's exact-penalty promise, on the QP where it is known not to hold (a known
defect, found in the thirteenth session: docs/results/envelope/s13-worst-cycle, "Noticed").

tests/data/keep_out_capped_qps.npz ("slack": record_capped.py there) is a tightened QP of
ST-MPC on track-keep-out (dp = (0.02, -0.02, 0.02, -0.1)) that HiGHS finds feasible, by a
margin of 2.6e-5, but whose hard minimiser has keep-out multipliers summing to 6.8e4 against
slack_penalty 1e4: the penalty is below the rule's bound (c > the sum of |mu| of a slack
group), so the soft QP takes a slack and the cycle drops its tubes. The test is what the
issue asks (the soft QP gives the hard QP's solution when that is feasible); it is expected
to fail until the penalty follows the multipliers, and turns into an error when it passes.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from test_declared_infeasible import _lp_margin
from test_envelope import _hard_by_quadprog
from test_infeasible_cycles import _soft_by_quadprog
from test_scaled_hard_attempt import _recorded as recorded_qp

from flightctl.config import QPSettings
from flightctl.qp import ProxQPSolver

DATA = os.path.join(os.path.dirname(__file__), "data", "keep_out_capped_qps.npz")


def _recorded(kind: str):
    return recorded_qp(DATA, prefix=f"{kind}_")


@pytest.mark.parametrize("kind", [
    "zero",      # feasible by 4.1e-3, multipliers 3.7e3 < c: the soft QP is exact
    pytest.param("slack", marks=pytest.mark.xfail(
        strict=True, reason="known defect: keep-out multipliers 6.8e4 above slack_penalty "
        "1e4 on a QP feasible by 2.6e-5 (s13-worst-cycle)")),
])
def test_the_soft_qp_is_the_hard_qp_where_that_is_feasible(kind):
    q, d = _recorded(kind)
    assert _lp_margin(q, np.zeros(13)) < 0                     # feasible (HiGHS)
    hard = _hard_by_quadprog(q, np.zeros(13))
    c = float(d["slack_penalty"])
    _, slack_ref = _soft_by_quadprog(q, np.zeros(13), d["group"], d["has_lower"],
                                     d["has_upper"], c)
    n_u, m = q.H.shape[0], q.C.shape[0]
    solver = ProxQPSolver(n_u // 4, m, QPSettings(), c, slack_group=d["group"],
                          row_sides=(d["has_lower"], d["has_upper"]))
    solver.load(q, soft_next=True)
    sol = solver.solve(np.zeros(13), hard_first=False)
    assert sol.status.ok
    assert slack_ref.max() <= 1e-9 and sol.slack.max() <= 1e-9, (slack_ref, sol.slack)
    np.testing.assert_allclose(sol.du, hard, atol=1e-3)     # ProxQP at its keep-out accuracy
