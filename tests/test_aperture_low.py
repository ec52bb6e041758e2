"""ST-MPC's two failures of the full aperture-low grid (issue 11 §5), judged by the plant.

The grid points g0371 and g0377 of the 5x5x3x6 grid, dp = (+0.02, -0.02, 0 / +0.01,
+0.1): the heavy corner with the CoM forward, outside E_p. With the tubes of the next QP
propagated along the solved plan's stages 0..N-1 (`tube_alignment: index`, the default)
ST-MPC reaches the gap below its lower edge; MPC and zoRO pass. With the tubes along the
stages 1..N that the next QP tightens (`time`, opt-in: it costs corner points of other
grids) it passes (docs/results/envelope/s13-aperture-low/README.md).
"""

from __future__ import annotations

import numpy as np
import pytest

import flightctl
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly

HEAVY_FORWARD_CORNER = [(0.02, -0.02, 0.0, 0.1), (0.02, -0.02, 0.01, 0.1)]


def _entered_the_wall(sc, r: np.ndarray) -> bool:
    """From the plant's positions alone: a sample over the footprint outside the gap
    (|z - h_z| > a_z, no tolerance), written out here, not `Aperture.violated`."""
    ap = sc.aperture
    over = ((r[:, 0] >= ap.x_range[0]) & (r[:, 0] <= ap.x_range[1])
            & (r[:, 1] >= ap.y_range[0]) & (r[:, 1] <= ap.y_range[1]))
    return bool(np.any(over & (np.abs(r[:, 2] - ap.center_z) > ap.half_height)))


@pytest.mark.parametrize("dp", HEAVY_FORWARD_CORNER, ids=["g0371", "g0377"])
def test_st_mpc_passes_the_low_aperture_at_the_heavy_forward_corner(dp):
    sc = load_scenario("aperture-low")
    res = fly(sc, flightctl.make_controller("st-mpc", sc, tube_alignment="time"),
              dp=np.array(dp))
    r = np.vstack([res.r, _last_plant_position(sc, res)])
    assert res.success, res.failure_reason
    assert not _entered_the_wall(sc, r)
    assert r[:, 0].max() > sc.aperture.x_range[1] + 1.0     # through the gap and beyond
    assert res.envelope["min_height_m"] > sc.envelope.floor_z_m


def test_with_index_aligned_tubes_st_mpc_enters_the_wall_there():
    """The same flight with the defaults (index-aligned tubes): the plant enters the wall
    (the check above catches it)."""
    sc = load_scenario("aperture-low")
    assert sc.controller.tube_alignment == "index"
    res = fly(sc, flightctl.make_controller("st-mpc", sc),
              dp=np.array(HEAVY_FORWARD_CORNER[0]))
    assert res.failure_reason == "aperture_violation"
    # the flight ends at the first sample in the wall: the plant's state after the last
    # command is that sample
    plant_r = np.vstack([res.r, _last_plant_position(sc, res)])
    assert _entered_the_wall(sc, plant_r)


def _last_plant_position(sc, res) -> np.ndarray:
    """The plant's position after the flight's last command (the record holds the states
    the commands were computed from; the plant stepped once more)."""
    from sitl.plant import Plant

    plant = Plant(sc.vehicle, sc.controller.dt_s, res.x[-1], np.array(res.dp))
    return plant.step(res.u[-1]).x[None, 0:3]
