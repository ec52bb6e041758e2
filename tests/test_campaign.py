"""Campaigns: grid and ellipsoid, metrics on hand-made data, the store, a tiny campaign
through the local pool and a Dask LocalCluster (identical results), resume after a kill."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import flightctl
from flightctl.campaign.execution import LocalPool, Progress, plan, run_campaign
from flightctl.campaign.grid import (
    axis_values,
    ellipsoid_points,
    inside_ellipsoid,
    make_grid,
    parse_grid,
    parse_shape,
)
from flightctl.campaign.metrics import (
    aperture_metrics,
    deviation_over_time,
    mean_std,
    tracking_metrics,
)
from flightctl.campaign.store import CampaignStore, IdentityMismatch, identity
from flightctl.campaign.tasks import deviation, rmse

REPO = Path(__file__).resolve().parents[1]
TRACK_DP_MAX = (0.04, 0.04, 0.02, 0.1)

SHORT_TRACK = """\
kind: tracking
description: "track-A, first 0.4 s (tests)"
vehicle: iris_sim
controller: tracking_sim
start: [0.0, 0.0, 1.0]
waypoints: [[0, 0, 1], [2, 0, 1.6], [2, 2, 1.0], [0, 2, 1.6], [0, 0, 1.0], [2, 0, 1.0]]
speed_m_s: 1.0
yaw: constant
duration_s: 0.4
"""

SHORT_APERTURE = """\
kind: aperture
description: "aperture, 1 s (tests)"
vehicle: iris_sim
controller: aperture
start: [0.0, 0.0, 2.0]
goal: [2.0, 0.0, 2.0]
aperture: {x_range: [0.9, 1.1], y_range: [-1.0, 1.0], center_z: 1.6, half_height: 0.1}
duration_s: 1.0
"""


# -- grid ---------------------------------------------------------------------------------

def test_parse_shape():
    assert parse_shape("5x5x3x6") == (5, 5, 3, 6)
    for bad in ("5x5x3", "5x5x3x0", "axbxcxd", ""):
        with pytest.raises(ValueError, match="--grid"):
            parse_shape(bad)


def test_parse_grid_takes_a_shape_or_points_inside():
    assert parse_grid("5x5x3x6") == (5, 5, 3, 6)
    assert parse_grid("inside:200") == "inside:200"
    for bad in ("inside:", "inside:0", "inside:-3", "inside:2.5", "inside:1000001"):
        with pytest.raises(ValueError, match="inside:M"):
            parse_grid(bad)


def test_points_inside_are_uniform_in_the_ellipsoid_and_repeatable():
    pts = ellipsoid_points(TRACK_DP_MAX, 4000)
    assert pts.shape == (4000, 4) and inside_ellipsoid(pts, TRACK_DP_MAX).all()
    np.testing.assert_array_equal(pts, ellipsoid_points(TRACK_DP_MAX, 4000))
    np.testing.assert_array_equal(pts[:10], ellipsoid_points(TRACK_DP_MAX, 10))
    # uniform in a 4-ball: P(radius <= r) = r^4, so the quartiles of the scaled radius
    # are 0.25^(1/4), 0.5^(1/4), 0.75^(1/4); and each coordinate is symmetric about 0
    radius = np.sqrt(np.sum((pts / np.array(TRACK_DP_MAX)) ** 2, axis=1))
    np.testing.assert_allclose(np.quantile(radius, [0.25, 0.5, 0.75]),
                               np.array([0.25, 0.5, 0.75]) ** 0.25, atol=0.01)
    np.testing.assert_allclose(pts.mean(axis=0) / np.array(TRACK_DP_MAX), 0.0, atol=0.01)


def test_axis_values_include_the_endpoints():
    np.testing.assert_allclose(axis_values(0.04, 5), [-0.04, -0.02, 0.0, 0.02, 0.04],
                               rtol=0, atol=1e-17)
    np.testing.assert_allclose(axis_values(0.1, 6), [-0.1, -0.06, -0.02, 0.02, 0.06, 0.1])
    assert axis_values(0.1, 6)[[0, -1]].tolist() == [-0.1, 0.1]   # endpoints exact
    np.testing.assert_array_equal(axis_values(0.02, 1), [0.0])


def test_default_grid_has_the_paper_size_and_hand_counted_inside_points():
    g = make_grid(TRACK_DP_MAX, (5, 5, 3, 6))
    assert g.shape == (450, 4)
    assert len({tuple(p) for p in g.tolist()}) == 450
    np.testing.assert_allclose(g.min(axis=0), -np.array(TRACK_DP_MAX))
    np.testing.assert_allclose(g.max(axis=0), TRACK_DP_MAX)
    # Scaled values: gx, gy in {0, +-.5, +-1}, gz in {0, +-1}, mp in {+-.2, +-.6, +-1}.
    # mp^2 = 1: all others 0 -> 2 points. mp^2 = .36 or .04: gz = 0 and (gx, gy) in
    # {(0,0), one +-.5, both +-.5} = 9 combos (a +-1 would exceed 1) -> 2 * 2 * 9 = 36.
    assert int(inside_ellipsoid(g, TRACK_DP_MAX).sum()) == 2 + 36
    # the last parameter varies fastest
    np.testing.assert_allclose(g[0], [-0.04, -0.04, -0.02, -0.1])
    np.testing.assert_allclose(g[1], [-0.04, -0.04, -0.02, -0.06])


def test_ellipsoid_classification_by_hand():
    pts = [(0.04, 0.0, 0.0, 0.0),       # 1.0: on the surface -> inside
           (0.02, 0.02, 0.0, 0.06),     # .25 + .25 + .36 = .86
           (0.02, 0.02, 0.0, 0.1),      # 1.5
           (0.0, 0.0, 0.02, 0.02),      # 1.04
           (0.0, 0.0, 0.0, 0.0)]
    np.testing.assert_array_equal(inside_ellipsoid(pts, TRACK_DP_MAX),
                                  [True, True, False, False, True])
    # a parameter without uncertainty: any deviation in it is outside
    np.testing.assert_array_equal(inside_ellipsoid([(0, 0, 0, 0.05), (0, 0, 0.001, 0)],
                                                   (0.04, 0.04, 0.0, 0.1)), [True, False])


def test_plan_has_nominal_grid_and_example_per_controller():
    p = plan(["mpc", "st-mpc"], TRACK_DP_MAX, (2, 1, 1, 2))
    nominal, rest = p["mpc"]
    assert nominal.run == "nominal" and nominal.dp == (0.0, 0.0, 0.0, 0.0)
    assert [s.run for s in rest] == ["g0000", "g0001", "g0002", "g0003", "example"]
    assert [s.dp for s in rest[:4]] == [(-0.04, 0.0, 0.0, -0.1), (-0.04, 0.0, 0.0, 0.1),
                                        (0.04, 0.0, 0.0, -0.1), (0.04, 0.0, 0.0, 0.1)]
    assert not any(s.inside for s in rest[:4])   # 1 + 1 = 2 > 1
    assert rest[-1].dp == (0.02, -0.02, 0.0, 0.05) and rest[-1].inside  # .25+.25+.25


# -- metrics ------------------------------------------------------------------------------

def test_deviation_and_rmse_on_hand_made_trajectories():
    r_nom = np.zeros((4, 3))
    r = np.array([[0.0, 0, 0], [3, 4, 0], [0, 0, 4], [1, 2, 2]])
    e = deviation(r, r_nom)
    np.testing.assert_allclose(e, [0, 5, 4, 3])
    assert rmse(e) == pytest.approx(math.sqrt((0 + 25 + 16 + 9) / 4))
    # a run that ended early is compared over the samples it flew
    np.testing.assert_allclose(deviation(r[:2], r_nom), [0, 5])
    np.testing.assert_allclose(deviation(r + 1.0, r + 1.0), 0.0)


def test_mean_std_population():
    assert mean_std([1.0, 3.0]) == (2.0, 1.0)
    m, s = mean_std([2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0])
    assert (m, s) == (5.0, 2.0)
    assert all(math.isnan(v) for v in mean_std([]))


def _row(controller, index, *, inside=True, success=True, t_pass=math.nan, dev=0.0,
         maxdev=0.0, sc=0.0, ic=0.0, rref=0.0, reason=""):
    return {"controller": controller, "run": "nominal" if index == -1 else f"g{index:04d}",
            "index": index, "inside": inside, "success": success, "failure_reason": reason,
            "t_pass": t_pass, "rmse_deviation_m": dev, "max_deviation_m": maxdev,
            "state_cost": sc, "input_cost": ic, "rmse_to_reference_m": rref}


def test_tracking_metrics_known_answers():
    rows = [_row("mpc", -1, rref=0.06),
            _row("mpc", 0, dev=0.1, maxdev=0.3, sc=100, ic=10),
            _row("mpc", 1, dev=0.3, maxdev=0.7, sc=300, ic=30, success=False),
            _row("st-mpc", -1, rref=0.08),
            _row("st-mpc", 0, dev=0.05, maxdev=0.1, sc=200, ic=5),
            _row("st-mpc", 1, dev=0.05, maxdev=0.2, sc=200, ic=7)]
    m = tracking_metrics(rows)
    assert m["mpc"]["rmse_deviation_mean"] == pytest.approx(0.2)
    assert m["mpc"]["rmse_deviation_std"] == pytest.approx(0.1)
    assert m["mpc"]["max_deviation"] == 0.7
    assert m["mpc"]["nominal_rmse"] == 0.06
    assert (m["mpc"]["state_cost_mean"], m["mpc"]["state_cost_std"]) == (200, 100)
    assert (m["mpc"]["input_cost_mean"], m["mpc"]["input_cost_std"]) == (20, 10)
    assert (m["mpc"]["runs"], m["mpc"]["failures"]) == (2, 1)
    assert m["st-mpc"]["rmse_deviation_std"] == 0.0
    assert (m["st-mpc"]["input_cost_mean"], m["st-mpc"]["input_cost_std"]) == (6, 1)


def test_aperture_metrics_known_answers():
    # points 0, 1 inside E_p; 2, 3, 4, 5 outside
    inside = [True, True, False, False, False, False]
    mpc_ok = [True, False, True, False, True, False]
    st_ok = [True, True, True, True, False, False]
    tp_mpc = [0.60, math.nan, 0.64, math.nan, 0.62, math.nan]
    tp_st = [0.70, 0.72, 0.74, 0.76, math.nan, math.nan]
    rows = []
    for i in range(6):
        rows.append(_row("mpc", i, inside=inside[i], success=mpc_ok[i], t_pass=tp_mpc[i],
                         reason="" if mpc_ok[i] else "aperture_violation"))
        rows.append(_row("st-mpc", i, inside=inside[i], success=st_ok[i], t_pass=tp_st[i],
                         reason="" if st_ok[i] else "solver_failed:max_iter"))
    m = aperture_metrics(rows)
    st, mp = m["st-mpc"], m["mpc"]
    assert (st["success_ie"], st["n_ie"]) == (100.0, 2)
    assert (st["success_nie"], st["n_nie"]) == (50.0, 4)
    # nbs: outside points where st-mpc or mpc fails: 3 (st ok), 4 (st fails), 5 -> 1/3
    assert st["n_nie_nbs"] == 3 and st["success_nie_nbs"] == pytest.approx(100 / 3)
    assert st["success_total"] == pytest.approx(400 / 6)
    # t_p over points where both succeed: 0 and 2
    assert st["n_tp"] == 2
    assert st["tp_mean"] == pytest.approx(0.72) and st["tp_std"] == pytest.approx(0.02)
    assert st["failures"] == {"solver_failed": 2}
    assert (mp["success_ie"], mp["success_nie"], mp["success_nie_nbs"]) == (50.0, 50.0, 0.0)
    assert mp["n_nie_nbs"] == 2     # points 3 and 5, where mpc fails
    assert mp["tp_mean"] == pytest.approx(0.62) and mp["n_tp"] == 3
    assert mp["failures"] == {"aperture_violation": 3}


def test_deviation_over_time_counts_early_ended_runs_while_flying():
    mean, std, count = deviation_over_time([np.array([0.0, 2.0, 4.0]), np.array([0.0, 4.0])], 3)
    np.testing.assert_allclose(mean, [0, 3, 4])
    np.testing.assert_allclose(std, [0, 1, 0])
    np.testing.assert_array_equal(count, [2, 2, 1])


def test_progress_plain_lines_when_not_a_terminal(tmp_path):
    import io

    buf = io.StringIO()
    p = Progress(3, buf, interval_s=3600.0, tty=False)
    p.update()
    p.update()
    p.update()
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2                    # the first line, then the final one
    assert lines[-1].startswith("campaign: 3/3 runs") and "runs/s" in lines[-1]
    assert "ETA" in lines[0]
    tty = io.StringIO()
    q = Progress(2, tty, tty=True)
    q.update()
    assert tty.getvalue().startswith("\r[") and "1/2 runs" in tty.getvalue()


# -- store --------------------------------------------------------------------------------

def test_store_refuses_another_campaign_and_drops_a_cut_line(tmp_path):
    scen = flightctl.load_scenario("track-A")
    store = CampaignStore(tmp_path / "c")
    ident = identity(scen, ["mpc"], (2, 1, 1, 2), {}, (0.02, -0.02, 0.0, 0.05))
    store.open(ident)
    store.open(ident)  # the same campaign: fine
    with pytest.raises(IdentityMismatch, match="grid"):
        store.open(identity(scen, ["mpc"], (3, 1, 1, 2), {}, (0.02, -0.02, 0.0, 0.05)))
    from flightctl.config import replace_path

    other = scen.with_controller(replace_path(scen.controller, "horizon", 30))
    with pytest.raises(IdentityMismatch, match="resolved_scenario"):
        store.open(identity(other, ["mpc"], (2, 1, 1, 2), {}, (0.02, -0.02, 0.0, 0.05)))
    row = {k: 0 for k in ("index", "samples", "solver_failures", "capped_radii")}
    row.update({k: 0.125 for k in ("gx", "gy", "gz", "mp", "t_pass", "rmse_to_reference_m",
                                   "rmse_deviation_m", "max_deviation_m", "state_cost",
                                   "input_cost", "saturated_fraction", "wall_s")})
    row.update(controller="mpc", run="g0000", inside=True, success=False,
               failure_reason="solver_failed:max_iter", worker="h:1")
    store.append(row, {"t": np.arange(3.0)})
    with open(store.runs_path, "a") as fh:
        fh.write("mpc,g0001,1,0.1")          # a kill in the middle of a line
    rows = store.rows()
    # the envelope columns the row did not give are read back empty
    assert len(rows) == 1 and {k: rows[0][k] for k in row} == row
    assert rows[0]["envelope_violations"] == "" and np.isnan(rows[0]["max_slack"])
    assert store.runs_path.read_text().endswith("\n")
    np.testing.assert_array_equal(store.series("mpc", "g0000")["t"], [0, 1, 2])


# -- end to end ---------------------------------------------------------------------------

# Identical flights differ by ~1e-15 between processes: some numeric library in the
# controller (ProxQP/Eigen or OpenBLAS) sums in an order that depends on the memory alignment
# of its inputs, which varies per allocation (see flightctl/campaign/tasks.py). Discrete
# outcomes must match exactly, continuous ones to rounding.
FLOAT_FIELDS = ("t_pass", "rmse_to_reference_m", "rmse_deviation_m", "max_deviation_m",
                "state_cost", "input_cost", "saturated_fraction", "min_height_m",
                "max_tilt_deg", "max_speed_m_s", "max_slack")


def _assert_same_results(rows_a, rows_b):
    assert len(rows_a) == len(rows_b)
    for ra, rb in zip(rows_a, rows_b, strict=True):
        assert {k: v for k, v in ra.items() if k not in FLOAT_FIELDS} == \
            {k: v for k, v in rb.items() if k not in FLOAT_FIELDS}
        for k in FLOAT_FIELDS:
            if ra[k] == "nan":
                assert rb[k] == "nan", k
            else:
                # max_slack: zero to the QP tolerance, not to rounding
                assert ra[k] == pytest.approx(rb[k], rel=1e-9,
                                              abs=1e-8 if k == "max_slack" else 1e-12), k


def _comparable(store: CampaignStore):
    rows = sorted(store.rows(), key=lambda r: (r["controller"], r["index"]))
    for r in rows:
        r.pop("wall_s")
        r.pop("worker")
        for k, v in r.items():
            if isinstance(v, float) and math.isnan(v):
                r[k] = "nan"
    return rows


@pytest.mark.slow
def test_tiny_campaign_pool_and_dask_give_identical_results(tmp_path):
    from distributed import Client, LocalCluster

    path = tmp_path / "short.yaml"
    path.write_text(SHORT_TRACK)
    scen = flightctl.load_scenario(path)
    kinds, shape = ["mpc", "st-mpc"], (2, 1, 1, 2)
    pool = LocalPool(2)
    rec = run_campaign(scen, kinds, shape, tmp_path / "pool", {}, pool, log=lambda *a: None,
                       progress_stream=open(os.devnull, "w"))
    pool.close()
    assert rec["runs_executed"] == 2 * (1 + 4 + 1) and rec["task_errors"] == 0
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        from flightctl.campaign.execution import DaskCluster

        rec_d = run_campaign(scen, kinds, shape, tmp_path / "dask", {}, DaskCluster(client),
                             log=lambda *a: None, progress_stream=open(os.devnull, "w"))
        # and the command line's --dask ADDRESS on the same cluster
        from flightctl.cli import main

        assert main(["campaign", "--scenario", str(path), "--controllers", "mpc,st-mpc",
                     "--grid", "2x1x1x2", "--dask", cluster.scheduler_address,
                     "--no-plots", "--out", str(tmp_path / "dask-cli")]) == 0
    assert rec_d["runs_executed"] == 12
    _assert_same_results(_comparable(CampaignStore(tmp_path / "dask-cli")),
                         _comparable(CampaignStore(tmp_path / "dask")))
    a, b = CampaignStore(tmp_path / "pool"), CampaignStore(tmp_path / "dask")
    rows_a, rows_b = _comparable(a), _comparable(b)
    assert len(rows_a) == 12
    _assert_same_results(rows_a, rows_b)
    assert all(r["samples"] == 20 for r in rows_a)
    # long-lived workers: at most one process per worker over the whole campaign
    assert len({r["worker"] for r in a.rows()}) <= 2
    assert all(r["rmse_deviation_m"] > 0 for r in rows_a if r["index"] >= 0)
    for r in rows_a:
        sa, sb = a.series(r["controller"], r["run"]), b.series(r["controller"], r["run"])
        assert sa.keys() == sb.keys()
        for k in sa:
            np.testing.assert_allclose(sa[k], sb[k], rtol=0, atol=1e-12)
    # the same command again: nothing to do
    pool = LocalPool(1)
    again = run_campaign(scen, kinds, shape, tmp_path / "pool", {}, pool, log=lambda *a: None,
                         progress_stream=open(os.devnull, "w"))
    pool.close()
    assert again["runs_planned"] == 0 and again["runs_executed"] == 0


def _cli(args, **kw):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen([sys.executable, "-m", "flightctl.cli", "campaign", *args],
                            cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True, **kw)


@pytest.mark.slow
def test_resume_after_kill_reruns_nothing_that_finished(tmp_path):
    path = tmp_path / "short_aperture.yaml"
    path.write_text(SHORT_APERTURE)
    out = tmp_path / "camp"
    args = ["--scenario", str(path), "--controllers", "mpc,st-mpc", "--grid", "3x1x1x3",
            "--workers", "1", "--out", str(out), "--progress-interval", "0"]
    proc = _cli(args)
    runs = out / "runs.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if runs.exists() and runs.read_text().count("\n") >= 1 + 4:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the campaign finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)     # the CLI and its pool workers
    proc.wait()
    before = runs.read_text()
    done = CampaignStore(out).rows()
    total = 2 * (1 + 9 + 1)
    assert 4 <= len(done) < total
    proc = _cli(args)
    output, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, output
    assert f"{total - len(done)} runs to do ({len(done)} already done)" in output
    after = CampaignStore(out).rows()
    assert len(after) == total
    assert len({(r["controller"], r["run"]) for r in after}) == total
    # the finished rows are untouched (a line cut by the kill was dropped)
    assert runs.read_text().startswith(before[:before.rfind("\n") + 1])
    sessions = CampaignStore(out).sessions()
    assert sessions[-1]["runs_executed"] == total - len(done)
    summary = (out / "summary.md").read_text()
    assert "Table VI" in summary and "ST-MPC" in summary and "--grid 3x1x1x3" in summary
    assert (out / "summary.csv").exists() and (out / "success_rates.png").exists()
    assert (out / "fig5_example.png").exists()
    # another grid into the same directory is refused
    proc = _cli([a if a != "3x1x1x3" else "2x1x1x2" for a in args])
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "different campaign" in output and "grid" in output


def test_tables_written_before_the_envelope_columns_are_read():
    """The stored campaigns of the paper's tables (docs/results/track-B, written before the
    envelope and estimation columns) are read with those columns empty."""
    from flightctl.campaign.store import COLUMNS, ENVELOPE_COLUMNS

    store = CampaignStore(Path(__file__).resolve().parents[1] / "docs/results/track-B")
    header = store.runs_path.read_text().splitlines()[0].split(",")
    assert tuple(header) == COLUMNS[:-len(ENVELOPE_COLUMNS)]
    rows = store.rows()
    assert len(rows) >= 450 and all(set(r) == set(COLUMNS) for r in rows)
    assert all(math.isnan(r["max_tilt_deg"]) for r in rows[:10])
