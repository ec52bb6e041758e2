"""The aperture rows on the approach (`aperture_lookahead_s`, issue 11): which stages carry
them, and a Table VI point that the N = 25 plan loses without them, judged on the plant's
true trajectory against the gap's geometry written out here."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import flightctl
from flightctl.campaign.command import apply_sets
from flightctl.envelope import INFINITY, PathConstraints
from flightctl.model import hover_state
from flightctl.scenario import Aperture, load_scenario
from sitl.closed_loop import fly

GAP = Aperture(x_range=(0.9, 1.1), y_range=(-1.0, 1.0), center_z=2.4, half_height=0.1)


def _touches_by_sampling(xy, v, lookahead_s, samples=4001):
    """The oracle: the straight path sampled densely, each sample tested for membership."""
    tau = np.linspace(0.0, lookahead_s, samples)
    p = xy[None, :] + tau[:, None] * v[None, :]
    return bool(np.any((p[:, 0] >= GAP.x_range[0]) & (p[:, 0] <= GAP.x_range[1])
                       & (p[:, 1] >= GAP.y_range[0]) & (p[:, 1] <= GAP.y_range[1])))


def test_reached_within_is_the_straight_path_touching_the_footprint():
    rng = np.random.default_rng(11)
    xy = rng.uniform([-0.5, -2.0], [2.5, 2.0], (200, 2))
    v = rng.normal(0.0, 3.0, (200, 2))
    v[:40, 1] = 0.0          # along x only, and standing still: the slab test's edge cases
    v[40:60] = 0.0
    for lookahead in (0.0, 0.1, 0.3):
        got = GAP.reached_within(xy, v, lookahead)
        want = [_touches_by_sampling(p, d, lookahead) for p, d in zip(xy, v, strict=True)]
        # a path that only grazes a corner may fall between two samples: none here
        assert got.tolist() == want, lookahead
    assert np.array_equal(GAP.reached_within(xy, v, 0.0), GAP.over_footprint(xy))
    # 0.5 m short at 4 m/s: reached after 0.1 s, so at 0.1 s but not at 0.09 s
    assert GAP.reached_within(np.array([0.5, 0.0]), np.array([4.0, 0.0]), 0.1)
    assert not GAP.reached_within(np.array([0.5, 0.0]), np.array([4.0, 0.0]), 0.09)
    # beyond the gap and flying away: never
    assert not GAP.reached_within(np.array([1.3, 0.0]), np.array([4.0, 0.0]), 1.0)


def test_the_row_holds_on_approaching_stages_only():
    N = 6
    x = np.tile(hover_state([0.0, 0.0, 2.0]), (N + 1, 1))
    x[1:, 0] = [0.3, 0.5, 0.7, 0.95, 1.2, 1.4]   # x_1..x_6 [m], flying +x at 3 m/s
    x[1:, 3] = 3.0
    rows_paper = PathConstraints(None, N, GAP).linearise(x)
    rows_ahead = PathConstraints(None, N, GAP, aperture_lookahead_s=0.1).linearise(x)
    held = lambda rows: rows.upper[:, 0] < INFINITY / 2   # noqa: E731
    assert held(rows_paper).tolist() == [False, False, False, True, False, False]
    # x + 0.3 m reaches 0.9 from 0.6 on: stages 3 (0.7) and 4 (over it)
    assert held(rows_ahead).tolist() == [False, False, True, True, False, False]
    np.testing.assert_allclose(rows_ahead.lower[2:4, 0], 2.3)
    np.testing.assert_allclose(rows_ahead.upper[2:4, 0], 2.5)


def _through_the_gap(x: np.ndarray, ap) -> tuple[bool, bool]:
    """(never inside the wall, beyond the gap at the end) of the true states x (K, 13)."""
    over = ((x[:, 0] >= ap.x_range[0]) & (x[:, 0] <= ap.x_range[1])
            & (x[:, 1] >= ap.y_range[0]) & (x[:, 1] <= ap.y_range[1]))
    wall = over & (np.abs(x[:, 2] - ap.center_z) > ap.half_height + 1e-3)
    return not np.any(wall), bool(x[-1, 0] > ap.x_range[1])


# Table VI, N = 25, Q_v = 0.02, grid point 5 of 5x5x3x6 (outside E_p), one of the 14 that
# ST-MPC passed before the envelope and lost at 51 deg (docs/results/wave2, "Why ST-MPC
# still loses points"); with own-stage it still hits the wall without the look-ahead.
LOST_POINT_DP = (-0.02, -0.02, -0.01, 0.1)


@pytest.mark.parametrize("lookahead_s, passes", [
    pytest.param(0.0, False, marks=pytest.mark.slow), (None, True)],
    ids=["paper-rows", "builtin-lookahead"])
def test_a_lost_table_vi_point_passes_with_the_rows_on_the_approach(lookahead_s, passes):
    sc = apply_sets(load_scenario("aperture"), {"horizon": 25, "weights.velocity": 0.02})
    if lookahead_s is not None:
        sc = dataclasses.replace(sc, controller=dataclasses.replace(
            sc.controller, aperture_lookahead_s=lookahead_s))
    assert sc.controller.aperture_lookahead_s == (0.0 if lookahead_s == 0.0 else 0.1)
    res = fly(sc, flightctl.make_controller("st-mpc", sc), dp=np.array(LOST_POINT_DP))
    clear, beyond = _through_the_gap(res.x, sc.aperture)
    assert (clear and beyond) is passes
    assert res.success is passes
    if passes:
        assert not any(res.envelope["envelope_violations"].values())
