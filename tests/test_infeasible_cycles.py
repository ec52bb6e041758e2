"""Cycles that hit infeasibility (issue 11, section 3): one soft QP, prepared ahead, and its
solution checked against an independent solver (quadprog, Goldfarb-Idnani) on every QP
of a flight whose state constraints cannot all be met.

The flight: the aperture at N = 25, Q_v = 0.05, dp = (0.02, 0, -0.01, 0.06) (Table VI's
hardest point of the worst-cycle measurements, docs/results/envelope/infeasible-cycles):
MPC's QPs need a slack in 10-13 cycles, zoRO's tightened QPs are infeasible in 10-20.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import quadprog
from test_envelope import _hard_by_quadprog

import flightctl
from flightctl.campaign.command import apply_sets
from flightctl.envelope import INFINITY
from flightctl.qp import SLACK_HESSIAN, SolveStatus
from flightctl.rti import SLACK_TOL
from sitl.closed_loop import fly

DP_HARD = (0.02, 0.0, -0.01, 0.06)


def _fly_recording(kind: str, **sets):
    """Fly the hard point (with `qp.predict_infeasibility`, opt-in, unless `sets` say
    otherwise); per call of the solver: the QP as solved (a copy), dx0, the result,
    whether the hard attempt ran and how it ended, and the cycle it belongs to."""
    sc = apply_sets(flightctl.load_scenario("aperture"),
                    {"horizon": 25, "weights.velocity": 0.05,
                     "qp.predict_infeasibility": True, **sets})
    c = flightctl.make_controller(kind, sc)
    solver = c.rti.solver
    calls, cycle, hard = [], [0], {}
    solve, hard_solve, feedback = solver.solve, solver.hard.solve, c.feedback

    def recorded_hard(dx0, deadline=None):
        sol = hard_solve(dx0, deadline)
        hard["status"] = sol.status
        return sol

    def recorded(dx0, deadline=None, hard_first=True, **kw):
        hard.clear()
        qp = dataclasses.replace(solver.problem, box_lower=solver.problem.box_lower.copy(),
                                 box_upper=solver.problem.box_upper.copy())
        soft_before = solver.soft_solves
        sol = solve(dx0, deadline, hard_first, **kw)
        calls.append(dict(cycle=cycle[0], qp=qp, dx0=dx0.copy(), sol=sol,
                          hard=hard.get("status"), soft=solver.soft_solves > soft_before))
        return sol

    def counted(x, t, *a, **k):
        cycle[0] += 1
        return feedback(x, t, *a, **k)

    solver.solve, solver.hard.solve, c.feedback = recorded, recorded_hard, counted
    result = fly(sc, c, dp=DP_HARD)
    return c, result, [call for call in calls if call["cycle"] > 0]   # not initialize's


def _soft_by_quadprog(q, dx0, groups, lower, upper, penalty):
    """The soft QP of ProxQPSolver (rows l - s_k <= C du <= u + s_k, c s + Z/2 s^2, s >= 0,
    inputs hard) built from the condensed QP alone and solved by Goldfarb-Idnani."""
    g = q.g + q.G_x0 @ dx0
    lo, hi = q.row_lower - q.C_x0 @ dx0, q.row_upper - q.C_x0 @ dx0
    n_u, n_s = len(g), int(groups.max()) + 1
    S = np.zeros((len(lo), n_s))
    S[np.arange(len(lo)), groups] = 1.0
    on = np.any(q.C != 0.0, axis=1)
    keep_lo = on & lower & (lo > -INFINITY / 2)
    keep_hi = on & upper & (hi < INFINITY / 2)
    eye = np.eye(n_u + n_s)
    A = np.vstack([eye[:n_u], -eye[:n_u], eye[n_u:],
                   np.hstack([q.C[keep_lo], S[keep_lo]]), np.hstack([-q.C[keep_hi], S[keep_hi]])])
    b = np.concatenate([q.box_lower, -q.box_upper, np.zeros(n_s), lo[keep_lo], -hi[keep_hi]])
    H = np.zeros((n_u + n_s, n_u + n_s))
    H[:n_u, :n_u] = q.H
    H[n_u:, n_u:] = SLACK_HESSIAN * np.eye(n_s)
    x = quadprog.solve_qp(H, -np.concatenate([g, np.full(n_s, penalty)]), A.T, b, 0)[0]
    return x[:n_u], x[n_u:]


@pytest.mark.parametrize("kind", ["mpc", "zoro"])
def test_a_cycle_that_hits_infeasibility_solves_one_soft_qp(kind):
    """No hard attempt runs to its cap (before: MPC 2, zoRO 10 per flight, 1.3-2.4 ms
    each): the cycle after a failed attempt, a slack or a near-infeasible QP solves the
    soft QP at once, prepared in the preparation phase. A cycle solves one QP, two only
    when a tightened QP needs a slack (then the untightened one)."""
    c, result, calls = _fly_recording(kind)
    assert result.success
    assert [call for call in calls if call["hard"] not in (None, SolveStatus.SOLVED)] == []
    slacked = [call for call in calls if call["sol"].status.ok
               and call["sol"].slack.max() > SLACK_TOL]
    assert len(slacked) >= 10                       # the flight does hit infeasibility
    per_cycle = np.bincount([call["cycle"] for call in calls])
    tightened = kind != "mpc"
    assert per_cycle.max() == (2 if tightened else 1)
    for call in slacked:
        assert call["soft"] and call["hard"] is None   # no hard attempt before it


@pytest.mark.parametrize("kind", ["mpc", "zoro"])
def test_every_qp_of_the_flight_against_quadprog(kind):
    """The soft QP ProxQP solved (prepared ahead, its box changed in place for the
    untightened re-solve) against quadprog's soft QP built from the condensed QP alone,
    to 1e-6; where no slack was needed, against quadprog's hard QP too (the tightened QP
    solved soft at once is the hard tightened QP's solution). Flown with the QP tolerance
    at 1e-10: at the default 1e-8 on the residuals the soft solutions are off by up to
    2e-5 in du, with this change as before it (median 2e-9)."""
    c, result, calls = _fly_recording(kind, **{"qp.eps_abs": 1e-10, "qp.max_iter": 200})
    solver = c.rti.solver
    groups = np.tile(np.arange(c.rti.constraint.n_rows), c.N)
    lower, upper = solver._lower, solver._upper
    checked = {"slack": 0, "no slack": 0}
    for call in calls:
        sol = call["sol"]
        if not (call["soft"] and sol.status.ok):
            continue
        du, slack = _soft_by_quadprog(call["qp"], call["dx0"], groups, lower, upper,
                                      solver.slack_penalty)
        np.testing.assert_allclose(sol.du, du, atol=1e-6)
        np.testing.assert_allclose(sol.slack, slack, atol=1e-6)
        if slack.max() < SLACK_TOL:
            np.testing.assert_allclose(sol.du, _hard_by_quadprog(call["qp"], call["dx0"]),
                                       atol=1e-6)
        checked["slack" if slack.max() >= SLACK_TOL else "no slack"] += 1
    assert checked["slack"] >= 10 and checked["no slack"] >= 1


def test_without_the_prediction_the_hard_attempts_run_to_their_cap():
    """`qp.predict_infeasibility: false` (the default) is the branch point's path
    (0cc8074, the same flights to 1.5e-12 m): there the same flight runs hard attempts to
    their cap, which is what the first test rules out (`qp.pair_certificate` off: it skips
    the attempts on QPs it proves infeasible, tests/test_rti.py)."""
    c, result, calls = _fly_recording("mpc", **{"qp.predict_infeasibility": False,
                                                "qp.pair_certificate": False})
    failed = [call for call in calls if call["hard"] not in (None, SolveStatus.SOLVED)]
    assert result.success and len(failed) >= 1
    assert all(call["hard"] is SolveStatus.MAX_ITER for call in failed)


def test_the_pair_certificate_skips_only_attempts_that_fail_and_flies_the_same(monkeypatch):
    """`qp.pair_certificate` (default) on zoRO's flight of the same point (the tightened QPs
    infeasible at the wall): each QP it proves infeasible (tightened: the cycle goes to the
    untightened QP at once; untightened: to its soft QP at once) is infeasible by an LP
    (HiGHS; rows widened by SLACK_TOL), its hard attempt is skipped (fewer attempts than
    without it), and the flight is the one without it (the same decisions)."""
    from scipy.optimize import linprog

    from flightctl.qp import ProxQPSolver

    proofs, test = [], ProxQPSolver.a_priori_certificate

    def recorded(self, dx0, slack):
        y = test(self, dx0, slack)
        if y is not None:
            q = self.problem
            proofs.append((q.C.copy(), q.row_lower - q.C_x0 @ dx0, q.row_upper - q.C_x0 @ dx0,
                           q.box_lower.copy(), q.box_upper.copy()))
        return y

    monkeypatch.setattr(ProxQPSolver, "a_priori_certificate", recorded)
    flights = {}
    for on in (True, False):
        c, result, calls = _fly_recording("zoro", **{"qp.predict_infeasibility": False,
                                                     "qp.pair_certificate": on})
        attempts = sum(call["hard"] is not None for call in calls)
        flights[on] = (np.asarray(result.x), attempts, c.rti.solver.a_priori_certificates)
    (x_on, attempts_on, proved), (x_off, attempts_off, _) = flights[True], flights[False]
    assert proved >= 1 and len(proofs) == proved and attempts_on <= attempts_off - proved
    np.testing.assert_allclose(x_on, x_off, atol=1e-9, rtol=0)
    for C, lo, hi, bl, bu in proofs:
        up, dn = hi < INFINITY / 2, lo > -INFINITY / 2
        lp = linprog(np.zeros(C.shape[1]), A_ub=np.vstack([C[up], -C[dn]]),
                     b_ub=np.r_[hi[up], -lo[dn]] + SLACK_TOL,
                     bounds=np.column_stack([bl, bu]), method="highs")
        assert lp.status == 2                      # infeasible
