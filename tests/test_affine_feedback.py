"""`qp.affine_feedback` (flightctl.affine): the prepared QP's solution as an affine map of dx0,
checked against solvers that did not produce it: quadprog (Goldfarb-Idnani, an active-set
method) and ProxQP solved from scratch, on random QPs and on the QPs of flights, including
the states where the active set changes and the map must refuse (the fallback fires)."""

from __future__ import annotations

import dataclasses

import numpy as np
import proxsuite
import pytest
import quadprog

import flightctl
from flightctl.affine import AffineFeedback
from flightctl.campaign.command import apply_sets
from flightctl.config import ConfigError, QPSettings, replace_path
from flightctl.envelope import INFINITY
from flightctl.qp import CondensedQP
from sitl.closed_loop import fly


def _by_quadprog(q: CondensedQP, dx0: np.ndarray):
    """(du, box multipliers, row multipliers) in ProxQP's convention (> 0: upper bound)."""
    g = q.g + q.G_x0 @ dx0
    lo, hi = q.row_lower - q.C_x0 @ dx0, q.row_upper - q.C_x0 @ dx0
    n = len(g)
    keep_lo, keep_hi = np.flatnonzero(lo > -INFINITY / 2), np.flatnonzero(hi < INFINITY / 2)
    A = np.vstack([np.eye(n), -np.eye(n), q.C[keep_lo], -q.C[keep_hi]])
    b = np.concatenate([q.box_lower, -q.box_upper, lo[keep_lo], -hi[keep_hi]])
    x, _, _, _, lam, _ = quadprog.solve_qp(q.H, -g, A.T, b, 0)
    box = lam[n:2 * n] - lam[:n]
    rows = np.zeros(len(lo))
    rows[keep_lo] -= lam[2 * n:2 * n + len(keep_lo)]
    rows[keep_hi] += lam[2 * n + len(keep_lo):]
    return x, box, rows


def _by_proxqp(q: CondensedQP, dx0: np.ndarray) -> np.ndarray:
    m = q.C.shape[0]
    qp = proxsuite.proxqp.dense.QP(len(q.g), 0, m, True)
    qp.settings.eps_abs, qp.settings.eps_rel = 1e-11, 0.0
    qp.settings.max_iter = 1000
    shift = q.C_x0 @ dx0
    qp.init(q.H, q.g + q.G_x0 @ dx0, None, None, q.C, q.row_lower - shift,
            q.row_upper - shift, q.box_lower, q.box_upper)
    qp.solve()
    assert qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
    return np.array(qp.results.x)


def _random_qp(rng: np.random.Generator, N: int = 3, R: int = 2) -> CondensedQP:
    n, m = 4 * N, N * R
    L = rng.normal(size=(n, n))
    H = L @ L.T / n + 0.1 * np.eye(n)
    C = rng.normal(size=(m, n))
    C[rng.random(m) < 0.2] = 0.0          # inert rows, as the envelope's before they bind
    inert = ~np.any(C != 0.0, axis=1)
    centre = rng.normal(scale=0.3, size=m)
    lower = np.where(inert | (rng.random(m) < 0.3), -INFINITY, centre - rng.uniform(0.2, 1, m))
    upper = np.where(inert | (rng.random(m) < 0.3), INFINITY, centre + rng.uniform(0.2, 1, m))
    box = rng.uniform(0.3, 1.0, n)
    return CondensedQP(H, rng.normal(size=n), rng.normal(scale=0.5, size=(n, 13)), -box, box,
                       C, rng.normal(scale=0.3, size=(m, 13)), lower, upper, None, None,
                       None, None)


def _active(box: np.ndarray, rows: np.ndarray, tol: float = 1e-7):
    return (tuple(np.sign(box) * (np.abs(box) > tol)),
            tuple(np.sign(rows) * (np.abs(rows) > tol)))


@pytest.mark.parametrize("steps", [0, 3])
def test_random_qps_against_quadprog_and_proxqp_and_the_fallback_fires(steps):
    """Random strictly convex QPs (box, two-sided/one-sided/inert rows, 12 inputs): the map's
    solution at dx0 against quadprog and ProxQP from scratch, to 1e-6 in du and in the
    multipliers, wherever the map accepts; where it refuses, quadprog's active set at dx0
    is another one than the map's (the fallback was needed). Both happen often. With
    `affine_feedback_steps` 3, the active-set steps solve some of the refused ones (against
    quadprog too) and leave others to the fallback."""
    rng = np.random.default_rng(11)
    accepted = refused = corrected = 0
    for _ in range(150):
        q = _random_qp(rng)
        a = AffineFeedback(3, q.C.shape[0], QPSettings(eps_abs=1e-10,
                                                        affine_feedback_steps=steps))
        if not a.prepare(q):
            continue
        at0 = a.solve(np.zeros(13))
        du0, box0, rows0 = _by_quadprog(q, np.zeros(13))
        np.testing.assert_allclose(at0.du, du0, atol=1e-6)
        for scale in (1e-3, 1e-2, 0.1, 0.5):
            dx0 = rng.normal(scale=scale, size=13)
            before = a.corrected
            sol = a.solve(dx0)
            try:
                du, box, rows = _by_quadprog(q, dx0)
            except ValueError:             # the QP is infeasible at dx0
                assert sol is None
                refused += 1
                continue
            if sol is not None:
                accepted += 1
                corrected += a.corrected > before
                np.testing.assert_allclose(sol.du, du, atol=1e-6)
                np.testing.assert_allclose(sol.du, _by_proxqp(q, dx0), atol=1e-6)
                np.testing.assert_allclose(sol.box_multipliers.ravel(), box, atol=1e-6)
                np.testing.assert_allclose(sol.row_multipliers, rows, atol=1e-6)
            else:
                refused += 1
                assert _active(box, rows) != _active(box0, rows0)
    assert accepted > 100 and refused > 50
    assert (corrected > 50) if steps else corrected == 0


def test_the_map_of_a_prepared_qp_is_of_that_qp_only():
    """The untightened re-solve replaces the box (and row bounds) of the prepared QP: the
    map is then not usable, nor for another QP."""
    rng = np.random.default_rng(3)
    q = _random_qp(rng)
    a = AffineFeedback(3, q.C.shape[0], QPSettings())
    assert a.prepare(q) and a.usable(q)
    q.box_lower = q.box_lower - 0.1
    assert not a.usable(q)
    assert not a.usable(_random_qp(rng))


def test_config_key_is_validated():
    sc = flightctl.load_scenario("track-A")
    assert not sc.controller.qp.affine_feedback   # opt-in
    assert replace_path(sc.controller, "qp.affine_feedback", True).qp.affine_feedback
    with pytest.raises(ConfigError, match="true or false"):
        replace_path(sc.controller, "qp.affine_feedback", "yes")


@pytest.mark.parametrize("steps", [0, 3])
def test_flight_qps_against_quadprog_and_the_same_flight(steps):
    """The aperture (tubes, soft envelope and aperture rows; 1.5 s: the approach, where the
    aperture's rows bind) flown with the option: every solve the map gave against quadprog
    on the QP as prepared, to 1e-6; the states where it refused are those where quadprog's
    active set differs; and the flight against the flight without the option (ProxQP every
    cycle), to 1e-5 m (ProxQP's own tolerance, eps_abs 1e-8 on the residuals). With the
    active-set steps (`qp.affine_feedback_steps` 3) likewise."""
    base = dataclasses.replace(flightctl.load_scenario("aperture"), duration_s=1.5)
    sc = apply_sets(base, {"qp.affine_feedback": True, "qp.affine_feedback_steps": steps})
    c = flightctl.make_controller("st-mpc", sc)
    a = c.rti.affine
    calls = []
    solve = a.solve

    def recorded(dx0):
        sol = solve(dx0)
        q = a.problem
        calls.append((CondensedQP(q.H.copy(), q.g.copy(), q.G_x0.copy(), q.box_lower.copy(),
                                  q.box_upper.copy(), q.C.copy(), q.C_x0.copy(),
                                  q.row_lower.copy(), q.row_upper.copy(), None, None, None,
                                  None), dx0.copy(), sol))
        return sol

    a.solve = recorded
    flown = fly(sc, c)
    assert a.accepted > 0.9 * len(calls)
    assert any(s is not None and np.any(s.row_multipliers != 0) for _, _, s in calls)
    assert any(s is not None and np.any(s.box_multipliers != 0) for _, _, s in calls)
    for q, dx0, sol in calls:
        if sol is not None:
            du, box, rows = _by_quadprog(q, dx0)
            np.testing.assert_allclose(sol.du, du, atol=1e-6)
            np.testing.assert_allclose(sol.row_multipliers, rows,
                                       atol=1e-6 * max(1.0, np.abs(rows).max()))
    # the fallback at states where the active set changes or the hard QP is infeasible:
    # larger deviations
    q, dx0, sol = calls[len(calls) // 2]
    a.prepare(q)
    refused = 0
    for k in range(13):
        e = np.zeros(13)
        e[k] = 0.5
        sol = a.solve(e)
        try:
            du, box, rows = _by_quadprog(q, e)
        except ValueError:      # "constraints are inconsistent": the hard QP is infeasible
            assert sol is None
            refused += 1
            continue
        if sol is None:
            refused += 1
            at0 = _by_quadprog(q, np.zeros(13))
            assert _active(box, rows) != _active(at0[1], at0[2])
        else:
            np.testing.assert_allclose(sol.du, du, atol=1e-6)
    assert refused > 0
    reference = fly(base, flightctl.make_controller("st-mpc", base))
    assert np.abs(np.asarray(flown.r) - np.asarray(reference.r)).max() < 1e-5


def test_the_service_s_solve_share_counts_only_feedbacks_that_ran_proxqp():
    """With the option, the service's `_feedback` cost (the next feedback's solve share,
    twice its median) learns only from feedbacks that ran ProxQP (`RTI.last_solve_affine`
    false): the map's ~0.05 ms ones would shrink the share below what a ProxQP solve of a
    cycle the map refuses needs. Lockstep service fed the state its plan predicts (the
    map holds), then one estimate far from it (the map refuses it: ProxQP, counted)."""
    from test_service_cycle import PERIOD_S, make_service, odometry, run

    from flightctl.model import hover_state

    sc = apply_sets(flightctl.load_scenario("track-A"), {"qp.affine_feedback": True})
    controller = flightctl.make_controller("st-mpc", sc, period_s=PERIOD_S)
    service, link, clock = make_service(sc, controller)
    t, k, ran_proxqp = 0.0, 0, 0
    for i in range(12):
        x = None if i < 2 else controller.rti.x_bar[0].copy()   # the plan's prediction
        if i == 10:
            x = hover_state(sc.start) + np.r_[np.zeros(3), 0.4, -0.3, 0.2, np.zeros(7)]
        odometry(link, sc, 1.0 + t, x=x)
        rec = run(service, clock, k, t)
        t, k = t + PERIOD_S, k + 1
        if rec.flight_t_s is not None and rec.qp_status == "solved":
            ran_proxqp += not controller.rti.last_solve_affine
        if i == 10:
            assert not controller.rti.last_solve_affine     # refused: ProxQP solved it
    assert controller.rti.affine.accepted >= 5
    assert len(service._feedback._ring) == ran_proxqp >= 1
