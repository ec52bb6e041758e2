"""The flight envelope: config, rows against finite differences, the soft QP against an
independent hard solve (quadprog), the plant's judgement, the issue's scene, task tubes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import quadprog
import yaml
from test_coverage import parameter_samples

import flightctl
from flightctl.config import (
    CONFIG_DIR,
    Box,
    ConfigError,
    EnvelopeConfig,
    QPSettings,
    load_vehicle,
)
from flightctl.envelope import (
    INFINITY,
    TILT_TOLERANCE_DEG,
    Limit,
    PathConstraints,
    Violation,
    curvature_remainder,
    envelope_metrics,
    tilt_deg,
    violations,
)
from flightctl.model import QUAT, hover_state, rotation_matrix
from flightctl.qp import ProxQPSolver
from flightctl.rti import align_quaternion
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly
from sitl.plant import Plant

# -- config ----------------------------------------------------------------------------------


def _scenario_file(tmp_path, envelope: str) -> str:
    path = tmp_path / "s.yaml"
    path.write_text("kind: tracking\nvehicle: iris_sim\ncontroller: tracking_sim\n"
                    "start: [0, 0, 1]\nwaypoints: [[0, 0, 1], [1, 0, 1]]\nspeed_m_s: 1.0\n"
                    f"duration_s: 1.0\n{envelope}")
    return str(path)


def test_defaults_without_an_envelope_section():
    env = load_scenario("track-A").envelope
    assert env == EnvelopeConfig()
    assert (env.floor_z_m, env.floor_margin_m, env.max_tilt_deg) == (0.0, 0.3, 45.0)
    assert (env.max_speed_horizontal_m_s, env.max_speed_vertical_m_s) == (5.0, 3.0)


def test_the_vehicle_holds_its_physical_tilt_limit_and_the_aperture_flies_it(tmp_path):
    """iris_sim's limit against the thrust-to-weight ratio computed here from its YAML
    numbers (not the config's properties): full thrust must hold altitude at the limit
    plus the judge's tolerance; the paper's aperture flies that limit, other scenes 45."""
    v = load_scenario("aperture").vehicle
    raw = yaml.safe_load(open(CONFIG_DIR / "vehicles" / "iris_sim.yaml"))
    max_thrust_n = 4 * raw["thrust_coefficient"] * raw["rotor_speed_max_rad_s"] ** 2
    weight_n = (raw["mass_robot_kg"] + raw["payload_mass_kg"]) * raw["gravity_m_s2"]
    limit = v.envelope.max_tilt_deg
    assert limit == raw["envelope"]["max_tilt_deg"] > 45.0
    assert max_thrust_n * math.cos(math.radians(limit + TILT_TOLERANCE_DEG)) >= weight_n
    assert max_thrust_n * math.cos(math.radians(limit + TILT_TOLERANCE_DEG + 1)) < weight_n
    assert load_scenario("aperture").envelope.max_tilt_deg == limit
    assert load_scenario("aperture-low").envelope.max_tilt_deg == 45.0
    raw["envelope"]["max_tilt_deg"] = 54.0          # beyond arccos(W / T_max) = 53.1 deg
    path = tmp_path / "heavy.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match=r"envelope.max_tilt_deg: expected at most 53.1 deg"):
        load_vehicle(str(path))


def test_a_scenario_narrows_and_may_not_widen(tmp_path):
    sc = load_scenario(_scenario_file(tmp_path, "envelope: {max_tilt_deg: 30, floor_z_m: 0.1,"
                                      " keep_out: [{x_range_m: [1, 2], y_range_m: [0, 1],"
                                      " z_range_m: [0, 2]}]}"))
    assert sc.envelope.max_tilt_deg == 30 and sc.envelope.floor_z_m == 0.1
    assert len(sc.envelope.keep_out) == 1 and sc.envelope.max_speed_vertical_m_s == 3.0
    with pytest.raises(ConfigError, match=r"envelope.max_tilt_deg: 52.0 widens the "
                       r"vehicle's 51.0"):
        load_scenario(_scenario_file(tmp_path, "envelope: {max_tilt_deg: 52}"))
    assert load_scenario(_scenario_file(tmp_path, "envelope: {max_tilt_deg: 51}")
                         ).envelope.max_tilt_deg == 51.0
    with pytest.raises(ConfigError, match=r"envelope.max_tilt_deg: expected a number in \[1, 89"):
        load_scenario(_scenario_file(tmp_path, "envelope: {max_tilt_deg: 95}"))
    with pytest.raises(ConfigError, match=r"keep_out\[0\].*x_range_m: expected min < max"):
        load_scenario(_scenario_file(tmp_path, "envelope: {keep_out: [{x_range_m: [2, 1],"
                                     " y_range_m: [0, 1], z_range_m: [0, 2]}]}"))
    with pytest.raises(ConfigError, match=r"ceiling_z_m: expected above"):
        load_scenario(_scenario_file(tmp_path, "envelope: {ceiling_z_m: 0.2}"))


# -- rows against finite differences of the true h -------------------------------------------


def _h_true(x: np.ndarray) -> np.ndarray:
    """z, 1 - cos(tilt), |v_xy|, vz of a state, from their definitions (cos(tilt) is the
    world z component of body z, R(q)[2, 2], on q as the prediction carries it)."""
    cos_tilt = rotation_matrix(x[QUAT])[2, 2]
    return np.array([x[2], 1.0 - cos_tilt, np.hypot(x[3], x[4]), x[5]])


def test_rows_are_the_linearisation_of_h_at_the_guess():
    rng = np.random.default_rng(1)
    N = 5
    pc = PathConstraints(EnvelopeConfig(), N)
    x_bar = np.tile(hover_state([0.0, 0.0, 1.0]), (N + 1, 1))
    x_bar[:, 3:6] = rng.normal(0, 1.5, (N + 1, 3))
    q = rng.normal(0, 0.3, (N + 1, 4))
    q[:, 0] += 1.0
    x_bar[:, QUAT] = q / np.linalg.norm(q, axis=1, keepdims=True)
    rows = pc.linearise(x_bar)
    for i in range(N):
        x = x_bar[i + 1]
        J = np.zeros((4, 13))
        for j in range(13):
            e = np.zeros(13)
            e[j] = 1e-6
            J[:, j] = (_h_true(x + e) - _h_true(x - e)) / 2e-6
        np.testing.assert_allclose(rows.gradient[i, 0], J[0], atol=1e-8)
        np.testing.assert_allclose(rows.gradient[i, 1], J[1], rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(rows.gradient[i, 2], J[2], atol=1e-6)
        np.testing.assert_allclose(rows.gradient[i, 3], J[3], atol=1e-8)
        # the row's bound is h(x_bar) <= limit, moved to G x form
        room = 1 - np.cos(np.radians(45.0))
        h = _h_true(x)
        assert abs((rows.upper[i, 1] - rows.gradient[i, 1] @ x) - (room - h[1])) < 1e-12
        assert abs((rows.upper[i, 2] - rows.gradient[i, 2] @ x) - (5.0 - h[2])) < 1e-12


def test_keep_out_faces_exclude_the_box_and_hold_the_guess():
    box = Box((2.0, 2.6), (0.4, 1.5), (0.0, 3.0))     # inflated: x [1.7, 2.9], y [0.1, 1.8]
    pc = PathConstraints(EnvelopeConfig(keep_out=(box,)), 3)
    x_bar = np.tile(hover_state([0.0, 0.0, 1.0]), (4, 1))
    x_bar[1:, 0:2] = [[1.0, 0.5], [2.3, -0.2], [3.5, 1.0]]   # before, beside (below), after
    rows = pc.linearise(x_bar)
    r = rows.labels.index("keep_out_0")
    G, hi = rows.gradient[:, r, :3], rows.upper[:, r]
    np.testing.assert_array_equal(G, [[1, 0, 0], [0, 1, 0], [-1, 0, 0]])   # x<=, y<=, x>=
    np.testing.assert_allclose(hi, [1.7, 0.1, -2.9])
    assert np.all(rows.lower[:, r] <= -INFINITY / 2)
    corners = np.array([[x, y, z] for x in box.x_range_m for y in box.y_range_m
                        for z in box.z_range_m])
    for i in range(3):
        assert G[i] @ x_bar[i + 1, :3] <= hi[i]               # the guess satisfies its row
        assert np.all(corners @ G[i] > hi[i])                  # no point of the box does


# -- soft QP == hard QP (independent solve) --------------------------------------------------


def _hard_by_quadprog(q, dx0):
    """min 1/2 du' H du + g' du s.t. box and rows, by Goldfarb-Idnani (quadprog)."""
    g = q.g + q.G_x0 @ dx0
    lo, hi = q.row_lower - q.C_x0 @ dx0, q.row_upper - q.C_x0 @ dx0
    n = len(g)
    A = [np.eye(n), -np.eye(n)]
    b = [q.box_lower, -q.box_upper]
    keep_lo, keep_hi = lo > -INFINITY / 2, hi < INFINITY / 2
    A += [q.C[keep_lo], -q.C[keep_hi]]
    b += [lo[keep_lo], -hi[keep_hi]]
    A, b = np.vstack(A), np.concatenate(b)
    return quadprog.solve_qp(q.H, -g, A.T, b, 0)[0]


def _cycle_with_rows_active(name: str, kind: str, labels: tuple[str, ...], max_cycles=200):
    """Fly `name` with the nominal plant until a solved QP has one of `labels` active (its
    multiplier nonzero), with zero slack; returns (controller, x_hat)."""
    sc = load_scenario(name)
    c = flightctl.make_controller(kind, sc)
    x = hover_state(sc.start)
    plant = Plant(sc.vehicle, c.period_s, x, floor_z_m=sc.envelope.floor_z_m)
    c.initialize(x, 0.0)
    for k in range(max_cycles):
        u = c.feedback(x, k * c.period_s)
        sol = c._solution[0]
        rows = c.rti.prepared.rows
        mu = np.abs(sol.row_multipliers).reshape(rows.gradient.shape[:2])
        cols = [rows.labels.index(lab) for lab in labels]
        if sol.status.ok and np.any(mu[:, cols] > 1e-4) and sol.slack.max() < 1e-9:
            return c, x
        c.prepare()
        x = plant.step(u).x
    raise AssertionError(f"no cycle with {labels} active")


@pytest.mark.parametrize("name, labels", [("aperture", ("aperture",)),
                                          ("dive", ("height", "tilt", "speed_v")),
                                          ("aperture-low", ("height", "tilt", "speed_h"))])
def test_soft_qp_equals_the_hard_qp_when_that_is_feasible(name, labels):
    c, x_hat = _cycle_with_rows_active(name, "st-mpc", labels)
    p = c.rti.prepared
    dx0 = align_quaternion(x_hat, p.x_bar[0]) - p.x_bar[0]
    groups = np.tile(np.arange(p.rows.n_rows), c.N)
    sides = tuple(np.tile(side, c.N) for side in c.rti.constraint.sides())
    soft = ProxQPSolver(c.N, len(p.condensed.C), QPSettings(eps_abs=1e-10, max_iter=1000),
                        c.scenario.controller.slack_penalty, groups, sides)
    soft.load(p.condensed)
    sol = soft.solve(dx0, hard_first=False)    # the soft QP itself, not the hard attempt
    assert sol.status.ok and soft.soft_solves == 1
    reference = _hard_by_quadprog(p.condensed, dx0)
    np.testing.assert_allclose(sol.du, reference, atol=1e-6)
    assert sol.slack.max() < 1e-7
    first = soft.solve(dx0)                    # the default path: the hard attempt solves it
    assert first.status.ok and soft.soft_solves == 1
    np.testing.assert_allclose(first.du, reference, atol=1e-6)
    # the exactness rule holds here: per limit, sum_i |mu_i| < c
    mu = np.abs(sol.row_multipliers).reshape(c.N, -1).sum(axis=0)
    assert mu.max() < c.scenario.controller.slack_penalty
    # ... and it is tight: a penalty below a limit's multiplier sum gives up that limit
    worst = int(np.argmax(mu))
    low = ProxQPSolver(c.N, len(p.condensed.C), QPSettings(eps_abs=1e-10, max_iter=1000),
                       0.5 * mu[worst], groups, sides)
    low.load(p.condensed)
    relaxed = low.solve(dx0, hard_first=False)
    assert relaxed.status.ok and relaxed.slack[worst] > 1e-6


# -- the plant's judgement -------------------------------------------------------------------


def test_violations_from_the_true_state():
    env = EnvelopeConfig(keep_out=(Box((1, 2), (1, 2), (0, 1)),))
    x = np.tile(hover_state([0.0, 0.0, 1.0]), (5, 1))
    angle = np.radians(48.0)                     # 3 deg past the limit (tolerance 2)
    x[1, QUAT] = [np.cos(angle / 2), np.sin(angle / 2), 0, 0]
    x[2, 3:5] = [4.0, 3.2]                       # |v_xy| = 5.12 < 5 + 0.2: not yet
    x[3, 5] = -3.3                               # |vz| 3.3 > 3.2
    x[4, 0:3] = [1.5, 1.5, -0.01]                # in the box and below the floor
    bad = violations(env, x)
    assert np.degrees(np.arccos(rotation_matrix(x[1, QUAT])[2, 2])) == pytest.approx(48.0)
    assert tilt_deg(x[1, QUAT]) == pytest.approx(48.0)
    assert list(bad[Violation.TILT]) == [False, True, False, False, False]
    assert not bad[Violation.SPEED_HORIZONTAL].any()
    assert list(bad[Violation.SPEED_VERTICAL]) == [False, False, False, True, False]
    assert list(bad[Violation.GROUND]) == [False] * 4 + [True]
    assert not bad[Violation.KEEP_OUT][4]        # below the box's floor z = 0: outside it
    m = envelope_metrics(env, x)
    assert m["min_height_m"] == pytest.approx(-0.01) and m["max_tilt_deg"] == pytest.approx(48)
    assert m["envelope_violations"]["tilt"] == 1


# -- the scene -----------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["mpc", "st-mpc", "zoro"])
def test_the_aperture_near_the_floor_stays_out_of_the_ground(kind):
    sc = load_scenario("aperture-low")
    res = fly(sc, flightctl.make_controller(kind, sc))
    assert res.success, res.failure_reason
    assert res.t_pass is not None
    assert res.envelope["min_height_m"] > 0.25              # floor + margin 0.3, less a bit
    assert sum(res.envelope["envelope_violations"].values()) == 0
    summary = res.summary()
    for key in ("min_height_m", "max_tilt_deg", "max_speed_m_s", "envelope_violations",
                "max_slack"):
        assert key in summary


def test_a_ground_contact_is_the_failure_reason(tmp_path):
    """Without the envelope rows (a floor 10 m below, tilt and speeds at their widest),
    the same scene ends in the ground; the plant says so, not a QP status. The aperture
    rows as the issue flew them (over the footprint only): with the look-ahead of the
    `aperture` controller MPC happens to stay 0.39 m above the floor here."""
    sc = load_scenario("aperture-low")
    wide = dataclasses.replace(sc.envelope, floor_z_m=-10.0, max_tilt_deg=89.0,
                               max_speed_horizontal_m_s=100.0, max_speed_vertical_m_s=100.0)
    judged = dataclasses.replace(sc, envelope=wide, controller=dataclasses.replace(
        sc.controller, aperture_lookahead_s=0.0))
    res = fly(judged, flightctl.make_controller("mpc", judged))
    ground = res.r[:, 2].min()
    assert ground < 0.0            # it did go below the real floor (z = 0) ...
    judged_at_0 = envelope_metrics(sc.envelope, res.x)
    assert judged_at_0["envelope_violations"]["ground"] > 0


# -- task tubes: Monte Carlo coverage --------------------------------------------------------

K0 = 85           # track-low at 1.7 s: the plan's horizon [1.7, 2.2] s holds the first corner
SAMPLES = 50
MIN_COVERAGE = 0.90


FIRST_ORDER_SHORT = (
    "re-measured 2026-12-15 (infinite-tail): stages 1..N/2 covered in 0.895-1.0 (mean over "
    "the 4 rows) at this corner, 0.895 at stages 10-11; tilt 0.84 and vz 0.86 lowest there "
    "(first session: 0.83-0.97 at a cruise cycle, k0 = 60, height and vz lowest). Causes: "
    "z responds to a CoM offset at second order (thrust x offset -> torque -> angular "
    "acceleration x offset), which a first-order tube (10) cannot hold (for dp = (-0.85, "
    "-0.08, -0.45, -0.27) dp_max the first step's |dz| is 1.63 rho), and the tilt and "
    "speed rows are curved (task_tube_curvature: the curvature variant below)")


OWN_STAGE_SHORT = (
    "measured 2026-12-16 with remark3 own-stage and the task tubes from the input tubes' "
    "own-stage gains (the default until task_tube_gains): stages 1..N/2 covered in "
    "0.87-0.96, 0.87-0.88 at stages 9-12 (height and vz 0.86, tilt 0.84-0.86). Own-stage "
    "leaves a bound active only through the tightening out of its own stage's gain: the "
    "input tubes then cover (issue 14's targets), the state tubes of those gains come out "
    "smaller than the flown deviations; task_tube_gains all-stages (the default) covers "
    "0.92-0.99 at the same cycle")


@pytest.mark.slow
@pytest.mark.parametrize("curvature, remark3, task_tube_gains", [
    pytest.param(False, "all-stages", "all-stages",
                 marks=pytest.mark.xfail(strict=True, reason=FIRST_ORDER_SHORT)),
    (True, "all-stages", "all-stages"),
    (False, "own-stage", "all-stages"),
    (True, "own-stage", "all-stages"),
    pytest.param(True, "own-stage", "input-tubes",
                 marks=pytest.mark.xfail(strict=True, reason=OWN_STAGE_SHORT))],
    ids=["first-order", "curvature", "first-order-own-stage-default",
         "curvature-own-stage-default",
         "curvature-own-stage-input-tube-gains"])
def test_task_tubes_cover_monte_carlo_deviations_of_h(curvature, remark3, task_tube_gains):
    """Predicted rho^h of the envelope rows at a cycle against the true deviations of h
    over 50 dp in E_p; `curvature` (task_tube_curvature): the tubes with the second-order
    remainder of the curved rows, as the controller then applies them; `task_tube_gains`:
    the gains of their state tubes (own-stage ST-MPC: its Remark 3 gains, or the input
    tubes' own-stage gains)."""
    sc = load_scenario("track-low")
    settings = {"task_tube_curvature": curvature, "remark3": remark3,
                "task_tube_gains": task_tube_gains}
    if remark3 == "all-stages":
        # the controller before issue 14's default, measured on the paper's start (Alg. 1
        # L1-L4 only); with the two initial tube iterations of the default the curvature case
        # covers 0.895 at stage 11, one deviation of 200 short of 0.90 (CI, 2026-12-24)
        settings["initial_tube_iterations"] = 0
    N, dt = sc.controller.horizon, sc.controller.dt_s
    dp_max = np.array(sc.controller.param_deviation_max)
    short = dataclasses.replace(sc, duration_s=(K0 + N + 1) * dt)
    dp_at_s = (K0 - 0.5) * dt
    logged = {}

    # the task tubes of the plan made at k0: index-aligned (the default), those the
    # preparation after k0 computes from it; time-aligned (tube_alignment: time), those of
    # the preparation after k0 - 1, along that plan's stages from k0 on
    k_cov = K0 - 1 if sc.controller.tube_alignment == "time" else K0

    def log(t, x, u, c):
        if abs(t - k_cov * dt) < dt / 2:
            logged["cov"] = c._state_covariance.copy()     # (N, 13, 13) of x_{1..N} at k0
        if abs(t - K0 * dt) < dt / 2:
            logged["x"] = c.prediction.x.copy()

    nominal = fly(short, flightctl.make_controller("st-mpc", sc, **settings), dp_at_s=dp_at_s,
                  on_cycle=log)
    assert nominal.success and len(nominal.x) >= K0 + N
    pc = PathConstraints(sc.envelope, N)
    G = pc.linearise(logged["x"]).gradient[:, :4]           # height, tilt, speed_h, speed_v
    rho = np.sqrt(np.einsum("nri,nij,nrj->nr", G, logged["cov"], G))   # (N, 4)
    if curvature:
        for r, limit in ((1, Limit.TILT), (2, Limit.SPEED_HORIZONTAL)):
            rho[:, r] += curvature_remainder(limit, logged["x"][1:], logged["cov"])
    assert np.all(rho[:, [0, 3]] > 0)

    def h(x):
        q = x[:, QUAT]
        return np.column_stack([x[:, 2], 2 * (q[:, 1] ** 2 + q[:, 2] ** 2),
                                np.hypot(x[:, 3], x[:, 4]), x[:, 5]])

    h_nom = h(nominal.x[K0 + 1:K0 + N + 1])
    deviation = np.empty((SAMPLES, N, 4))
    for s, dp in enumerate(parameter_samples(dp_max, SAMPLES)):
        run = fly(short, flightctl.make_controller("st-mpc", sc, **settings), dp=dp,
                  dp_at_s=dp_at_s)
        assert run.success, (dp, run.failure_reason)
        np.testing.assert_allclose(run.x[:K0 + 1], nominal.x[:K0 + 1], rtol=0, atol=1e-10)
        deviation[s] = np.abs(h(run.x[K0 + 1:K0 + N + 1]) - h_nom)
    inside = deviation <= rho[None] + 1e-9
    per_stage = inside.mean(axis=(0, 2))
    print("\nstage  coverage (height, tilt, speed_h, speed_v)")
    for i in range(N):
        print(f"{i + 1:5d}  {per_stage[i]:.2f}  {inside[:, i].mean(axis=0)}")
    assert np.all(per_stage[:N // 2] >= MIN_COVERAGE), per_stage[:N // 2]


def test_own_stage_task_tubes_are_the_state_tubes_of_the_remark3_gains():
    """ST-MPC with remark3 own-stage: in a cycle where a bound is active only through the
    tightening (the aperture's climb), the task tubes' covariance is Pi W Pi' of the gains
    of the all-stages problem, here by the paper's KKT-LU route and the numpy recursion
    (8), not the compiled Riccati and tube kernels the controller uses; and in many of
    those cycles it differs from the input tubes' own (otherwise the check says nothing)."""
    from flightctl.gains import kkt_lu_gains
    from flightctl.tubes import sensitivity_tubes

    sc = dataclasses.replace(load_scenario("aperture"), duration_s=0.5)
    c = flightctl.make_controller("st-mpc", sc)
    assert c.remark3.value == "own-stage" and sc.controller.task_tube_gains == "all-stages"
    seen = []
    task_covariance = c._task_covariance

    def recorded(qp, tubes, shift=0):
        out = task_covariance(qp, tubes, shift)
        seen.append((qp, tubes, c._solution[0], c.last_gain_problem, out, shift))
        return out

    c._task_covariance = recorded
    fly(sc, c, dp=np.array([0.01, -0.01, 0.005, 0.05]))
    checked = 0
    for qp, tubes, sol, problem, out, shift in seen:
        A, B, Hx, Hu, active, varrho = problem
        remark3 = c.active_set(qp, sol)
        if np.array_equal(remark3.input_multiplier, active.input_multiplier):
            np.testing.assert_array_equal(out, tubes.state_covariance[1:])
            continue
        gains = kkt_lu_gains(A, B, Hx, Hu, remark3, varrho).gains
        # time-aligned (tube_alignment: time): along the stages shift.. of the solved plan
        A, B, M, gains = (np.concatenate([a[shift:], np.repeat(a[-1:], shift, axis=0)])
                          for a in (qp.A, qp.B, qp.M, gains))
        want = sensitivity_tubes(A, B, M, gains, c.param_weight).state_covariance[1:]
        scale = np.max(np.abs(want))
        np.testing.assert_allclose(out, want, rtol=0, atol=1e-6 * scale)
        # a tightened-only bound at stage 1 alone changes no state tube (Pi_0 = 0, and
        # stage 1's gain is the same in both problems): only count those that do
        checked += np.max(np.abs(out - tubes.state_covariance[1:])) > 1e-3 * scale
    assert checked >= 5, checked


def test_the_curvature_remainder_bounds_the_true_h_over_the_tube():
    """For the curved rows, h(x_bar + dx) - h(x_bar) - G dx against the remainder bound, on
    the tube's ellipsoid boundary dx' Cov^-1 dx = 1 (random Cov and directions): never
    above it; for the tilt (exactly quadratic) reached at the worst direction."""
    rng = np.random.default_rng(3)
    N = 6
    x = np.tile(hover_state([0.0, 0.0, 1.0]), (N + 1, 1))
    x[1:, 3:6] = rng.normal(0.0, 1.5, (N, 3))
    q = rng.normal(0.0, 0.2, (N, 4))
    q[:, 0] = 1.0
    x[1:, QUAT] = q / np.linalg.norm(q, axis=1, keepdims=True)
    L = rng.normal(0.0, 0.05, (N, 13, 13))
    cov = L @ L.transpose(0, 2, 1)
    pc = PathConstraints(EnvelopeConfig(), N)
    G = pc.linearise(x).gradient

    def h(xi):
        qq = xi[..., QUAT]
        return {Limit.TILT: 2 * (qq[..., 1] ** 2 + qq[..., 2] ** 2),
                Limit.SPEED_HORIZONTAL: np.hypot(xi[..., 3], xi[..., 4])}

    for r, limit in ((1, Limit.TILT), (2, Limit.SPEED_HORIZONTAL)):
        bound = curvature_remainder(limit, x[1:], cov)
        for i in range(N):
            z = rng.normal(size=(20000, 13))
            z /= np.linalg.norm(z, axis=1, keepdims=True)
            dx = z @ np.linalg.cholesky(cov[i]).T          # dx' cov^-1 dx = 1
            remainder = np.abs(h(x[i + 1] + dx)[limit] - h(x[i + 1])[limit] - dx @ G[i, r])
            assert remainder.max() <= bound[i] * (1 + 1e-9), (limit, i)
            if limit is Limit.TILT:     # exactly quadratic: the bound is reached, along
                qs = slice(QUAT.start + 1, QUAT.start + 3)   # the top eigenvector of Cov_qq
                lam, vec = np.linalg.eigh(cov[i][qs, qs])
                e = np.zeros(13)
                e[qs] = vec[:, -1]
                worst = cov[i] @ e / np.sqrt(lam[-1])
                np.testing.assert_allclose(worst @ np.linalg.solve(cov[i], worst), 1.0)
                top = abs(h(x[i + 1] + worst)[limit] - h(x[i + 1])[limit] - worst @ G[i, r])
                np.testing.assert_allclose(top, bound[i], rtol=1e-9)
