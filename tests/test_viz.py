"""flightctl.viz: .rrd recordings read back with rerun's own API; the loop never waits."""

from __future__ import annotations

import json
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from flightctl import load_scenario, make_controller  # noqa: E402
from flightctl.cli import main  # noqa: E402
from flightctl.viz import Frame, TubeLogger, parse_sinks  # noqa: E402
from flightctl.viz.layout import (  # noqa: E402
    ENTITIES_3D,
    ENTITIES_APERTURE,
    ENTITIES_ESTIMATION,
    ENTITIES_PLOTS,
    matrix_to_quat_xyzw,
    tube_ellipsoids,
)
from sitl.closed_loop import fly  # noqa: E402


def read_rrd(path) -> dict:
    """entity path -> list of (is_static, pyarrow RecordBatch)."""
    out: dict = {}
    for chunk in RrdReader(path).stream():
        out.setdefault(chunk.entity_path, []).append((chunk.is_static,
                                                       chunk.to_record_batch()))
    return out


def temporal_rows(chunks, column: str) -> list[tuple[int, object]]:
    """(time ns, value) of every temporal row of `column`, sorted by time."""
    rows = []
    for static, rb in chunks:
        if static or column not in rb.schema.names:
            continue
        times = rb.column("time").cast("int64").to_pylist()
        values = rb.column(column).to_pylist()
        rows += [(t, v) for t, v in zip(times, values, strict=True) if v is not None]
    return sorted(rows, key=lambda r: r[0])


def quat_to_matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_sim_rerun_save_records_every_cycle(tmp_path, capsys):
    path = tmp_path / "a.rrd"
    rc = main(["sim", "--scenario", "aperture", "--controller", "st-mpc", "--rerun", "save",
               str(path)])
    assert rc == 0
    assert "150 cycles logged, 0 dropped" in capsys.readouterr().out
    data = read_rrd(path)
    for entity in ENTITIES_3D + ENTITIES_APERTURE + ENTITIES_PLOTS + ("world/envelope/floor",):
        assert "/" + entity in data, entity
    scenario = load_scenario("aperture")
    cycles = int(round(scenario.duration_s / scenario.controller.dt_s))
    drone = temporal_rows(data["/world/drone"], "Transform3D:translation")
    assert len(drone) == cycles
    assert len(temporal_rows(data["/world/tube"], "Ellipsoids3D:half_sizes")) == cycles
    rotor = temporal_rows(data["/plots/rotor0"], "Scalars:scalars")
    assert len(rotor) == cycles
    assert [t for t, _ in rotor] == [round(k * scenario.controller.dt_s * 1e9)
                                     for k in range(cycles)]
    # static data shadows temporal data of the same component: styles only
    for entity, column in (("/world/path", "LineStrips3D:strips"),
                           ("/world/reference/now", "Points3D:positions"),
                           ("/world/drone", "Transform3D:translation"),
                           ("/plots/rotor0", "Scalars:scalars")):
        assert not any(column in rb.schema.names for static, rb in data[entity] if static)
    assert len(temporal_rows(data["/world/path"], "LineStrips3D:strips")) == cycles - 1
    # styles once, static; nominal bounds in every row
    names = [rb.column("SeriesLines:names").to_pylist()[0]
             for static, rb in data["/plots/rotor0"] if static]
    assert names[0][:3] == ["command", "u_min", "u_max"]
    v = scenario.vehicle
    assert all(np.isclose(vals[1], v.input_min) and np.isclose(vals[2], v.input_max)
               for _, vals in rotor)


def test_tube_half_axes_match_the_prediction(tmp_path):
    scenario = load_scenario("aperture")
    controller = make_controller("st-mpc", scenario, horizon=25)
    path = tmp_path / "tube.rrd"
    logger = TubeLogger(scenario, [["save", str(path)]], queue_size=1000)
    chosen_k, seen = 20, {}

    def on_cycle(t, x, u, ctrl):
        logger.log_cycle(t, x, u, ctrl)
        if len(seen) == 0 and round(t / ctrl.period_s) == chosen_k:
            p = ctrl.prediction
            seen.update(t=t, P=p.position_tube.copy(), r=p.x[:, 0:3].copy(),
                        rho=p.rho_u.copy(), u=u.copy())

    fly(scenario, controller, on_cycle=on_cycle)
    logger.close()
    assert logger.dropped == 0 and logger.errors == 0
    data = read_rrd(path)
    t_ns = round(seen["t"] * 1e9)
    row = dict(temporal_rows(data["/world/tube"], "Ellipsoids3D:half_sizes"))[t_ns]
    quat = dict(temporal_rows(data["/world/tube"], "Ellipsoids3D:quaternions"))[t_ns]
    centers = dict(temporal_rows(data["/world/tube"], "Ellipsoids3D:centers"))[t_ns]
    half = np.array(row)
    P = seen["P"]
    assert half.shape == (26, 3)
    assert np.max(half) > 1e-4                          # ST-MPC: non-trivial tubes
    expected = np.sqrt(np.maximum(np.linalg.eigvalsh(P), 0.0))
    np.testing.assert_allclose(np.sort(half, axis=1), expected, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.array(centers), seen["r"], atol=1e-5)
    for i in range(1, 26):                              # R diag(h^2) R' = P
        R = quat_to_matrix(quat[i])
        np.testing.assert_allclose(R @ np.diag(half[i] ** 2) @ R.T, P[i],
                                   atol=1e-6 * max(1.0, np.abs(P[i]).max()))
    # tightened bounds of stages 1..3 = u_max - rho[j], u_min + rho[j]
    vals = dict(temporal_rows(data["/plots/rotor2"], "Scalars:scalars"))[t_ns]
    v = scenario.vehicle
    assert np.isclose(vals[0], seen["u"][2], rtol=1e-6)
    for n, j in enumerate((1, 2, 3)):
        assert np.isclose(vals[3 + 2 * n], v.input_max - seen["rho"][j, 2], rtol=1e-6)
        assert np.isclose(vals[4 + 2 * n], v.input_min + seen["rho"][j, 2], rtol=1e-6)


def _fake_controller(N=25):
    rng = np.random.default_rng(0)
    A = rng.normal(size=(N + 1, 3, 3))
    return SimpleNamespace(
        kind="st-mpc",
        prediction=SimpleNamespace(x=rng.normal(size=(N + 1, 13)), u=rng.normal(size=(N, 4)),
                                   rho_u=np.abs(rng.normal(size=(N, 4))),
                                   position_tube=A @ np.swapaxes(A, 1, 2),
                                   status=SimpleNamespace(value="solved"), qp_iterations=7),
        times=SimpleNamespace(feedback=0.2, preparation=1.0, gains=0.3, tubes=0.1))


class StalledLogger(TubeLogger):
    """A sink that blocks (e.g. a viewer whose socket buffer is full) until released."""

    def __init__(self, *a, **kw):
        self.release = threading.Event()
        super().__init__(*a, **kw)

    def _write(self, frame):
        self.release.wait()
        super()._write(frame)


def test_stalled_sink_drops_frames_and_never_blocks_the_loop(tmp_path):
    scenario = load_scenario("aperture")
    ctrl = _fake_controller()
    queue = 16
    logger = StalledLogger(scenario, [["save", str(tmp_path / "s.rrd")]], queue_size=queue)
    n = 400
    call_ms = []
    for k in range(n):
        t0 = time.perf_counter()
        logger.log_cycle(k * 0.02, np.zeros(13), np.ones(4), ctrl)
        call_ms.append((time.perf_counter() - t0) * 1e3)
    assert logger.enqueued + logger.dropped == n
    assert n - queue - 1 <= logger.dropped <= n - queue
    assert np.median(call_ms) < 0.3, np.median(call_ms)
    # the sink never returns, so a call that waited on it would never return either; the
    # bound only has to be far above this VM's scheduling stalls (up to ~80 ms seen)
    assert max(call_ms) < 500.0
    logger.release.set()
    logger.close()
    assert logger.logged == logger.enqueued
    dropped = temporal_rows(read_rrd(tmp_path / "s.rrd")["/plots/dropped_frames"],
                            "Scalars:scalars")
    assert dropped[-1][1] == [float(logger.dropped)]


def test_stalled_sink_in_a_real_flight(tmp_path):
    scenario = load_scenario("aperture")
    controller = make_controller("st-mpc", scenario, horizon=25)
    logger = StalledLogger(scenario, [["save", str(tmp_path / "f.rrd")]], queue_size=8)
    call_ms = []

    def on_cycle(t, x, u, ctrl):
        t0 = time.perf_counter()
        logger.log_cycle(t, x, u, ctrl)
        call_ms.append((time.perf_counter() - t0) * 1e3)

    result = fly(scenario, controller, on_cycle=on_cycle)
    assert result.success and len(call_ms) == len(result.t) == 150
    assert logger.enqueued <= 9 and logger.enqueued + logger.dropped == 150
    assert np.median(call_ms) < 0.3
    logger.release.set()
    logger.close()
    assert logger.logged == logger.enqueued


def test_frame_copies_the_controller_arrays():
    ctrl = _fake_controller()
    f = Frame.from_controller(0.5, np.zeros(13), np.ones(4), ctrl)
    ctrl.prediction.x[:] = 0.0
    ctrl.prediction.position_tube[:] = 0.0
    assert np.any(f.x_pred != 0.0) and np.any(f.position_tube != 0.0)
    assert f.times == (0.2, 1.0, 0.3, 0.1) and f.qp_iterations == 7
    ctrl.prediction = None                               # not prepared yet: state only
    f = Frame.from_controller(0.0, np.zeros(13), np.ones(4), ctrl)
    assert f.x_pred is None and f.position_tube is None and f.u is not None


def test_tube_ellipsoids_known_rotation():
    c, s = np.cos(0.3), np.sin(0.3)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    P = R @ np.diag([0.04, 0.01, 0.0009]) @ R.T
    half, quat = tube_ellipsoids(P[None])
    np.testing.assert_allclose(np.sort(half[0]), [0.03, 0.1, 0.2], rtol=1e-9)
    Rq = quat_to_matrix(quat[0])
    np.testing.assert_allclose(Rq @ np.diag(half[0] ** 2) @ Rq.T, P, atol=1e-12)
    np.testing.assert_allclose(matrix_to_quat_xyzw(R), [0, 0, np.sin(0.15), np.cos(0.15)],
                               atol=1e-12)
    half0, _ = tube_ellipsoids(np.zeros((2, 3, 3)))      # standard MPC: zero tubes
    assert np.all(half0 == 0.0)


def test_every_kth_cycle(tmp_path):
    scenario = load_scenario("aperture")
    logger = TubeLogger(scenario, [["save", str(tmp_path / "e.rrd")]], every=3)
    for k in range(10):
        logger.log_cycle(k * 0.02, np.zeros(13), np.ones(4), _fake_controller())
    logger.close()
    assert (logger.logged, logger.skipped, logger.dropped) == (4, 6, 0)
    rows = temporal_rows(read_rrd(tmp_path / "e.rrd")["/world/tube"], "Ellipsoids3D:centers")
    assert [t for t, _ in rows] == [round(k * 0.02 * 1e9) for k in (0, 3, 6, 9)]


def test_parse_sinks():
    assert parse_sinks([["spawn"], ["connect"], ["connect", "rerun+http://h:1/proxy"],
                        ["save", "a.rrd"]]) == [
        ("spawn", None), ("connect", "rerun+http://127.0.0.1:9876/proxy"),
        ("connect", "rerun+http://h:1/proxy"), ("save", "a.rrd")]
    for bad in (["save"], ["open", "x"], ["spawn", "x"]):
        with pytest.raises(ValueError, match="--rerun"):
            parse_sinks([bad])
    assert main(["sim", "--scenario", "aperture", "--rerun", "save"]) == 2


def test_replay_of_a_service_log(tmp_path, capsys):
    scenario = load_scenario("aperture")
    ctrl = _fake_controller()
    log = tmp_path / "serve.jsonl"
    lines = [{"k": 0, "flight_t_s": None, "mode": "disarmed", "qp_status": None}]
    for k in range(1, 6):
        lines.append({"k": k, "tick_s": 100.0 + 0.02 * k, "flight_t_s": 0.02 * (k - 1),
                      "mode": "nominal", "qp_status": "solved", "qp_iterations": 5 + k,
                      "rho_u_max": 0.01 * k, "feedback_ms": 0.2, "preparation_ms": 1.5,
                      "gains_ms": 0.3, "tubes_ms": 0.1, "work_ms": 2.0,
                      "command_rad_s": [600.0, 610.0, 620.0, 630.0],
                      "position": [0.01 * k, 0.0, 2.0]})
    full = Frame.from_controller(0.1, np.r_[0.1, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0],
                                 np.ones(4), ctrl)
    lines.append({"flight_t_s": 0.1, "qp_status": "solved", **full.to_record()})
    lines.append({"summary": {"cycles": 7}, "extra": {}})
    log.write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    out = tmp_path / "replay.rrd"
    assert main(["replay", str(log), "--scenario", "aperture", "--rerun", "save",
                 str(out)]) == 0
    assert "6 cycles" in capsys.readouterr().out
    data = read_rrd(out)
    assert len(temporal_rows(data["/world/drone"], "Transform3D:translation")) == 6
    assert len(temporal_rows(data["/plots/tube_radius/max"], "Scalars:scalars")) == 5
    rotor = temporal_rows(data["/plots/rotor1"], "Scalars:scalars")
    s = scenario.vehicle.input_scale_rad2_s2
    assert np.isclose(rotor[0][1][0], 610.0 ** 2 / s)
    half = temporal_rows(data["/world/tube"], "Ellipsoids3D:half_sizes")
    assert len(half) == 1
    np.testing.assert_allclose(np.sort(np.array(half[0][1]), axis=1),
                               np.sqrt(np.linalg.eigvalsh(ctrl.prediction.position_tube)),
                               rtol=1e-5)


def test_estimate_band_and_shrinking_tubes_in_the_recording(tmp_path):
    path = tmp_path / "est.rrd"
    dp = [0.03, -0.02, 0.0, 0.08]
    rc = main(["sim", "--scenario", "aperture", "--controller", "st-mpc", "--estimate",
               "--dp", *map(str, dp), "--json", str(tmp_path / "est.json"),
               "--rerun", "save", str(path)])
    assert rc in (0, 1)                    # the flight's own outcome is not under test
    record = json.loads((tmp_path / "est.json").read_text())["estimation"]["series"]
    data = read_rrd(path)
    for entity in ENTITIES_ESTIMATION:
        assert "/" + entity in data, entity
    scenario = load_scenario("aperture")
    delta = np.array(scenario.controller.param_deviation_max)
    p_true = np.array(scenario.vehicle.nominal_params) + dp
    p_hat, half = np.array(record["p_hat"]), np.array(record["param_halfwidth"])
    for i, name in enumerate(("gx", "gy", "gz", "mp")):
        rows = temporal_rows(data[f"/plots/estimate/{name}"], "Scalars:scalars")
        vals = np.array([v for _, v in rows])
        assert len(rows) == len(p_hat)
        # p_hat -+ sqrt(W_ii) and the plant's p, as the JSON record (a second route) has them
        np.testing.assert_allclose(vals[:, 0], p_hat[:, i], atol=1e-12)
        np.testing.assert_allclose(vals[:, 2] - vals[:, 0], half[:, i], atol=1e-12)
        np.testing.assert_allclose(vals[:, 3], p_true[i])
    shrink = np.array([v for _, v in temporal_rows(data["/plots/param_halfwidth"],
                                                   "Scalars:scalars")])
    np.testing.assert_allclose(shrink[0], 1.0)           # the first cycle: the prior box
    assert np.all(shrink[-1][[0, 1, 3]] < 0.2)           # the tubes' W has shrunk
    np.testing.assert_allclose(shrink, half / delta, atol=1e-12)
    # and the position tubes drawn shrink with it (same flight, same recording)
    tube = [np.max(v) for _, v in temporal_rows(data["/world/tube"], "Ellipsoids3D:half_sizes")]
    assert tube[-1] < 0.5 * max(tube[:5])
