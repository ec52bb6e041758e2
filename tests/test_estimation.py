"""Online estimation of p = (gx, gy, gz, m_p): judged against the true p the data came from.

The data of the unit tests come from the controller's own discrete model with the true p
(the "nominal model" of issue 13), driven by a simple attitude stabiliser that knows the
true p (a data generator, not under test), so that recovery can be exact.
"""

import dataclasses
import json

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.stats import chi2

from flightctl import make_controller
from flightctl.campaign.store import LAYOUTS, CampaignStore
from flightctl.campaign.tasks import RunSpec, run_flight
from flightctl.cli import main
from flightctl.config import ConfigError, EstimationConfig, replace_path
from flightctl.estimation import OneStepModel, ParameterEstimator, hover_input
from flightctl.model import allocation_matrix, hover_state
from flightctl.scenario import load_scenario
from sitl.closed_loop import convergence_times, fly

SCENARIO = load_scenario("track-A")
VEHICLE = SCENARIO.vehicle
DT = SCENARIO.controller.dt_s
DELTA = np.array(SCENARIO.controller.param_deviation_max)
P_TRUE = np.array(VEHICLE.nominal_params) + np.array([0.03, -0.02, 0.015, 0.08])


def _estimator(**settings) -> ParameterEstimator:
    cfg = EstimationConfig(enabled=True, **settings)
    return ParameterEstimator(VEHICLE, DT, DELTA, cfg)


def _stabiliser(x, p, rng, amp=0.05, tilt_rad=0.0):
    """Rotor inputs that hold hover (or a roll `tilt_rad`) for the true p, times
    (1 + amp * noise) per rotor for excitation."""
    m, g = VEHICLE.mass_robot_kg + p[3], VEHICLE.gravity_m_s2
    q_ref_v = np.array([np.sin(tilt_rad / 2), 0.0, 0.0])
    qv, w = x[7:10] * np.sign(x[6]), x[10:13]
    tau = (-2.0 * (qv - q_ref_v) * np.array([3, 3, 1]) - 0.3 * w
           + m * g * np.cross(p[:3], [0.0, 0.0, 1.0]))
    thrust = m * g * (1 - 2 * (x[2] - 1.0)) - 2 * m * x[5]
    u = np.linalg.solve(allocation_matrix(VEHICLE), np.r_[thrust, tau])
    return u * (1 + amp * rng.normal(size=4))


def _fly_model(est, p_of_k, steps, rng, noise_std=None, tilt=None, record=None, amp=0.05):
    """Feed `est` `steps` samples of the model with p_of_k(k); returns the last state."""
    plant = OneStepModel(VEHICLE, DT)
    x = hover_state([0.0, 0.0, 1.0])
    for k in range(steps):
        p = p_of_k(k)
        u = _stabiliser(x, p, rng, amp, tilt_rad=0.0 if tilt is None else tilt(k))
        plant(x, u, p)
        x_next = plant.x_next.copy()
        if noise_std is not None:
            x_next += noise_std * rng.normal(size=13)
        result = est.update(x, u, x_next)
        if record is not None:
            record(k, p, result)
        x = x_next
    return x


def _rocking(k):
    return 0.25 * np.sin(2 * np.pi * k * DT / 1.0)       # +-14 deg roll at 1 Hz


def test_exact_recovery_without_noise():
    errors = []
    for steps in (150, 300):                            # 3 s and 6 s of data
        est = _estimator()
        _fly_model(est, lambda k: P_TRUE, steps, np.random.default_rng(0), tilt=_rocking)
        errors.append(np.abs(est.p_hat - P_TRUE))
        assert est.jumps == 0
        # The covariance says how well it knows: the error is far inside its std.
        assert np.all(errors[-1] < 0.1 * est.std)
    err = errors[0]
    assert np.all(err[:2] < 1e-6) and err[2] < 1e-4 and err[3] < 1e-4, err   # m, kg
    # What is left is the prior's pull, which the exact data keep wearing down.
    assert np.all(errors[1] < 0.6 * errors[0]), errors


def test_nees_within_chi2_bounds_with_noise():
    # Process noise of exactly the covariance the filter assumes, p drawn from its prior.
    est = _estimator(random_walk=(0.0, 0.0, 0.0, 0.0))
    std = 1 / np.sqrt(est.inv_noise)
    rng = np.random.default_rng(1)
    runs, steps = 30, 60
    nees = np.zeros((runs, steps))
    for r in range(runs):
        while True:
            p = est.p_nominal + rng.normal(size=4) * np.sqrt(np.diag(est.prior_covariance))
            if np.all(p > est.lower) and np.all(p < est.upper):
                break
        est.reset()

        def record(k, p_true, _result, r=r):
            e = est.p_hat - p_true
            nees[r, k] = e @ np.linalg.solve(est.covariance, e)

        _fly_model(est, lambda k, p=p: p, steps, rng, noise_std=std, record=record)
        assert est.jumps == 0, "the payload-change test fired with no change"
    mean = nees.mean(axis=0)                     # average over runs: chi2(4 runs) / runs
    lo, hi = chi2.ppf([0.025, 0.975], 4 * runs) / runs
    assert np.mean((mean >= lo) & (mean <= hi)) >= 0.85, mean
    assert lo <= nees.mean() <= hi


def test_identifiability_fisher_information():
    """Which motion identifies which parameter: the rank of sum M' R^-1 M."""
    est = _estimator()
    model = OneStepModel(VEHICLE, DT)
    p_c = est.p_nominal
    u_h = np.full(4, hover_input(VEHICLE, p_c[3]))

    def fisher(states, inputs):
        info = np.zeros((4, 4))
        for x, u in zip(states, inputs, strict=True):
            model(x, u, p_c)
            info += model.M.T @ (est.inv_noise[:, None] * model.M)
        return info

    def gz_blind(x, u):
        info = fisher([x] * 10, [u] * 10)
        assert np.linalg.matrix_rank(info[np.ix_([0, 1, 3], [0, 1, 3])]) == 3
        return np.allclose(info[2], 0.0, atol=1e-12 * np.abs(info).max())

    hover = hover_state([0, 0, 1])
    assert gz_blind(hover, u_h)                        # hover: gx, gy, m_p but not gz
    tilted = hover.copy()
    tilted[6:10] = [np.cos(0.15), np.sin(0.15), 0.0, 0.0]               # 17 deg roll
    assert gz_blind(tilted, u_h)                       # a tilt alone: no gz either
    yawing = hover.copy()
    yawing[12] = 2.0                                   # rad/s about z
    assert gz_blind(yawing, u_h)
    assert gz_blind(hover, 1.1 * u_h)                  # nor a vertical acceleration
    rolling = hover.copy()
    rolling[10] = 1.0                                  # rad/s about x
    assert not gz_blind(rolling, u_h)
    assert not gz_blind(hover, u_h * np.array([1.0, 1.05, 1.0, 0.95]))   # roll accel
    # In flight: the gz std shrinks only once the drone rocks; gx, gy, m_p at once.
    est_hover, est_rock = _estimator(), _estimator()
    _fly_model(est_hover, lambda k: P_TRUE, 50, np.random.default_rng(2), amp=0.0)
    _fly_model(est_rock, lambda k: P_TRUE, 50, np.random.default_rng(2), amp=0.0,
               tilt=_rocking)
    assert est_hover.std[2] >= 0.99 * DELTA[2]        # nothing learnt about gz
    assert est_rock.std[2] < 0.2 * DELTA[2]
    assert np.all(est_hover.std[[0, 1, 3]] < 0.1 * DELTA[[0, 1, 3]])


def test_projection_is_the_covariance_metric_projection():
    est = _estimator()
    rng = np.random.default_rng(3)
    for _ in range(100):
        A = rng.normal(size=(4, 4))
        P = A @ A.T * np.diag([0.05, 0.05, 0.05, 0.3]) ** 2 + 1e-6 * np.eye(4)
        p = est.p_nominal + rng.normal(size=4) * np.array([0.15, 0.15, 0.15, 0.8])
        q = est.project(p, P)
        assert np.all(q >= est.lower) and np.all(q <= est.upper)
        info = np.linalg.inv(P)
        ref = minimize(lambda z, p=p, info=info: (z - p) @ info @ (z - p),
                       np.clip(p, est.lower, est.upper),
                       jac=lambda z, p=p, info=info: 2 * info @ (z - p),
                       bounds=list(zip(est.lower, est.upper, strict=True)), method="L-BFGS-B",
                       options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 2000})
        assert (q - p) @ info @ (q - p) <= ref.fun * (1 + 1e-6) + 1e-12


def test_estimate_stays_in_the_physical_set():
    # The true payload lies above the configured range: the estimate sits on its bound.
    est = _estimator(payload_mass_range_kg=(0.1, 0.25), com_bound_m=(0.02, 0.1, 0.1))
    seen = []
    _fly_model(est, lambda k: P_TRUE, 100, np.random.default_rng(4),
               record=lambda k, p, r: seen.append(est.p_hat.copy()))
    seen = np.array(seen)
    assert np.all(seen >= est.lower) and np.all(seen <= est.upper)
    assert est.p_hat[3] == pytest.approx(0.25) and est.p_hat[0] == pytest.approx(0.02)


def test_config_rejects_an_impossible_set():
    with pytest.raises(ConfigError, match="payload_mass_range_kg"):
        EstimationConfig(payload_mass_range_kg=(0.3, 0.2))
    with pytest.raises(ConfigError, match="estimation.confidence"):
        replace_path(SCENARIO.controller, "estimation.confidence", 1.5)
    with pytest.raises(ConfigError, match="outside com_bound_m"):
        _estimator(payload_mass_range_kg=(0.5, 1.0))          # nominal 0.2 kg outside
    with pytest.raises(ConfigError, match="Delta p_max > 0"):
        ParameterEstimator(VEHICLE, DT, (0.04, 0.04, 0.0, 0.1), EstimationConfig())


def test_payload_change_is_detected_and_the_estimate_reconverges():
    est = _estimator()
    std = 1 / np.sqrt(est.inv_noise)
    change = 100
    p_after = P_TRUE + np.array([0.0, 0.0, 0.0, -0.1])      # the drop of a 0.1 kg payload
    fired, errors = [], []

    def record(k, p, result):
        if result.jump_detected:
            fired.append(k)
        errors.append(est.p_hat - p)

    _fly_model(est, lambda k: P_TRUE if k < change else p_after, 200,
               np.random.default_rng(5), noise_std=0.3 * std, tilt=_rocking, record=record)
    errors = np.abs(np.array(errors))
    assert fired and fired[0] >= change and fired[0] <= change + 3, fired
    assert len(fired) == 1
    settled = change + 25                                   # 0.5 s after the change
    assert np.all(errors[settled:, 3] <= 0.02) and np.all(errors[settled:, :2] <= 0.005)
    # Without the test, the random walk alone takes far longer to follow the drop.
    slow, slow_err = _estimator(jump_false_alarm=1e-12), []
    slow.jump_threshold = np.inf
    _fly_model(slow, lambda k: P_TRUE if k < change else p_after, 200,
               np.random.default_rng(5), noise_std=0.3 * std, tilt=_rocking,
               record=lambda k, p, r: slow_err.append(abs(slow.p_hat[3] - p[3])))
    assert slow_err[settled] > 2 * errors[settled, 3] + 0.005


@pytest.mark.parametrize("kind", ["mpc", "st-mpc", "st-mpc-lqr", "zoro"])
def test_closed_loop_with_estimation(kind):
    sc = dataclasses.replace(SCENARIO, duration_s=2.0)
    dp = np.array([0.03, -0.03, 0.015, 0.08])
    ctrl = make_controller(kind, sc, **{"estimation.enabled": True})
    assert ctrl.estimator is not None
    res = fly(sc, ctrl, dp=dp)
    assert res.success, res.failure_reason
    e = res.estimation
    p_true = np.array(VEHICLE.nominal_params) + dp
    assert np.allclose(e["p_true"], p_true)
    err = np.abs(np.array(e["p_hat"]) - p_true)
    assert np.all(err[:2] <= 1e-3) and err[3] <= 0.01, err      # m, kg
    assert np.allclose(e["p_error"], np.array(e["p_hat"]) - p_true)
    W = np.array(e["series"]["param_weight"])
    W0 = np.diag(DELTA**2)
    assert np.allclose(W[0], W0)                   # the first cycle is today's controller
    scaled = np.einsum("ij,kjl,lm->kim", np.diag(1 / DELTA), W, np.diag(1 / DELTA))
    assert np.all(np.linalg.eigvalsh(scaled) <= 1 + 1e-9)      # never beyond the prior
    assert np.trace(scaled[-1]) < 0.05 * 4                      # and it shrank
    assert np.allclose(ctrl.prediction.p_hat, e["p_hat"])
    # The prediction model really is p_hat: the QP's linearisation point uses it.
    assert np.allclose(ctrl.rti.linearisation.p_in, ctrl.estimator.p_hat)


def test_estimation_shrinks_the_input_tubes():
    sc = dataclasses.replace(SCENARIO, duration_s=1.5)
    dp = [0.03, -0.03, 0.015, 0.08]
    rho = {}
    for on in (False, True):
        ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": on})
        res = fly(sc, ctrl, dp=dp, log_tubes=True)
        rho[on] = res.rho_u[-10:].max()
    assert rho[True] < 0.2 * rho[False], rho


def test_sim_estimate_json(tmp_path, monkeypatch):
    (tmp_path / "short.yaml").write_text(
        "kind: tracking\nvehicle: iris_sim\ncontroller: tracking_sim\nstart: [0, 0, 1]\n"
        "waypoints: [[0, 0, 1], [1, 0, 1.3]]\nspeed_m_s: 1.0\nduration_s: 1.0\n")
    monkeypatch.chdir(tmp_path)
    rc = main(["sim", "--scenario", "short.yaml", "--controller", "mpc", "--estimate",
               "--dp", "0.02", "0", "0", "0.05", "--json", "out.json"])
    record = json.loads((tmp_path / "out.json").read_text())
    assert rc == 0
    e = record["estimation"]
    assert len(e["series"]["t"]) == len(record["t"]) == 50
    assert len(e["p_std"]) == 4 and np.asarray(e["series"]["param_weight"]).shape == (50, 4, 4)
    assert abs(e["p_error"][3]) < 0.01
    assert record["provenance"]["settings"]["scenario"]["controller"]["estimation"]["enabled"]


def test_convergence_times_on_a_known_error_series():
    t = np.arange(10) * 0.1
    err = np.zeros((10, 4))
    err[:3, 3] = 0.05                      # m_p off until t = 0.3 s
    err[5, 0] = 0.01                       # gx leaves the box once, at 0.5 s
    err[:, 2] = 1.0                        # gz is not judged
    p_true = np.zeros((10, 4))
    c = convergence_times(t, err, p_true)
    assert c["t_converged_s"] == pytest.approx(0.6) and c["t_reconverged_s"] is None
    p_true[7:, 3] = 0.1                    # a pick-up: the segment after it is timed apart
    err[7:9, 3] = 0.1
    c = convergence_times(t, err, p_true)
    assert c["t_converged_s"] == pytest.approx(0.6)
    assert c["t_reconverged_s"] == pytest.approx(0.2)
    err[-1, 1] = 0.006                     # not settled at the end: never converged
    assert convergence_times(t, err, p_true)["t_reconverged_s"] is None


def test_campaign_row_carries_the_estimate(tmp_path):
    sc = dataclasses.replace(SCENARIO, duration_s=1.0)
    sc = dataclasses.replace(sc, controller=replace_path(sc.controller,
                                                         "estimation.enabled", True))
    dp = (0.02, -0.02, 0.0, 0.05)
    out = run_flight(sc, RunSpec("st-mpc", "g0000", 0, dp, True))
    row = out["row"]
    p_true = np.array(VEHICLE.nominal_params) + dp
    p_hat = np.array([row[f"p_hat_{n}"] for n in ("gx", "gy", "gz", "mp")])
    err = np.array([row[f"p_error_{n}"] for n in ("gx", "gy", "gz", "mp")])
    assert np.allclose(err, p_hat - p_true)
    assert abs(err[3]) <= 0.02 and np.all(np.abs(err[:2]) <= 0.005)
    assert 0 <= row["t_converged_s"] < 1.0 and row["estimator_jumps"] == 0
    half = np.array([row[f"w_half_{n}"] for n in ("gx", "gy", "gz", "mp")])
    assert np.all(half <= DELTA + 1e-12) and np.all(half[[0, 1, 3]] < 0.5 * DELTA[[0, 1, 3]])
    store = CampaignStore(tmp_path)
    store.append(row)
    back = store.rows()[0]
    assert back["p_hat_mp"] == row["p_hat_mp"] and back["t_converged_s"] == row["t_converged_s"]
    # without an estimator the columns are empty; a table begun before them goes on as it was
    off = dataclasses.replace(sc, controller=replace_path(sc.controller,
                                                          "estimation.enabled", False))
    plain = run_flight(off, RunSpec("mpc", "g0001", 1, dp, True))["row"]
    assert np.isnan(plain["p_hat_mp"]) and np.isnan(plain["t_converged_s"])
    old = CampaignStore(tmp_path / "old")
    old.root.mkdir()
    old.runs_path.write_text(",".join(LAYOUTS[1]) + "\n")
    old.append(row)
    assert old.runs_path.read_text().splitlines()[0] == ",".join(LAYOUTS[1])
    assert np.isnan(old.rows()[0]["p_hat_mp"])


def test_campaign_estimate_is_the_same_campaign_as_the_set(monkeypatch):
    import flightctl.campaign.command as command

    seen = []
    monkeypatch.setattr(command, "main_from_args", lambda args: seen.append(args.set) or 0)
    assert main(["campaign", "--scenario", "track-A", "--estimate", "--out", "x"]) == 0
    assert main(["campaign", "--scenario", "track-A", "--set", "estimation.enabled=true",
                 "--out", "x"]) == 0
    assert [command.parse_sets(s) for s in seen] == [{"estimation.enabled": True}] * 2


def test_tube_factor_against_lapack():
    """The compiled Jacobi factor L (L L' = W) against LAPACK's eigendecomposition of the
    scaled covariance, capped at the prior box, over random covariances of every scale."""
    from scipy.linalg import eigh

    est = _estimator()
    c = chi2.ppf(est.config.confidence, 4)
    rng = np.random.default_rng(4)
    for trial in range(200):
        A = rng.normal(size=(4, 4))
        scale = DELTA * 10 ** rng.uniform(-5, 0.5, 4)
        P = (A @ A.T) * np.outer(scale, scale)
        if trial % 3 == 0:
            P = np.diag(np.diag(P))
        est.covariance = P
        L = est.param_factor()
        lam, V = eigh(c * P / np.outer(DELTA, DELTA))
        W_ref = (DELTA[:, None] * V * np.minimum(np.maximum(lam, 0), 1)) @ (V.T * DELTA)
        np.testing.assert_allclose(L @ L.T, W_ref, atol=1e-12 * np.abs(W_ref).max())


def test_per_row_tube_quantile_holds_each_row_with_the_confidence():
    """`tube_quantile: per-row`: every tightened row's radius rho = sqrt(theta' W theta) is
    the `confidence` quantile of |theta' dp| for dp ~ N(0, P) (Monte Carlo, numpy's own
    draws), where the default ellipsoid (chi^2(4)) over-covers each row (99.97 % at 0.99)
    and holds dp jointly with the confidence. Below the prior cap W = c P exactly."""
    rng = np.random.default_rng(11)
    A = rng.normal(size=(4, 4))
    P = (A @ A.T + 0.5 * np.eye(4)) * np.outer(DELTA, DELTA) * 1e-3   # far inside the cap
    samples = rng.multivariate_normal(np.zeros(4), P, size=200_000)
    thetas = rng.normal(size=(20, 4)) / DELTA
    n = len(samples)
    for quantile, dof in (("ellipsoid", 4), ("per-row", 1)):
        est = _estimator(tube_quantile=quantile, confidence=0.99)
        est.covariance = P
        W = est.param_weight()
        np.testing.assert_allclose(W, chi2.ppf(0.99, dof) * P, rtol=1e-9)
        rho = np.sqrt(np.einsum("ip,pq,iq->i", thetas, W, thetas))
        inside_row = (np.abs(samples @ thetas.T) <= rho).mean(axis=0)
        inside_joint = (np.einsum("kp,pq,kq->k", samples, np.linalg.inv(W), samples)
                        <= 1).mean()
        tol = 4 * np.sqrt(0.01 * 0.99 / n)
        if quantile == "per-row":
            assert np.all(np.abs(inside_row - 0.99) <= tol), inside_row
            assert abs(inside_joint - chi2.cdf(chi2.ppf(0.99, 1), 4)) <= 4 * np.sqrt(
                0.16 * 0.84 / n)
        else:
            assert np.all(inside_row >= 0.999), inside_row
            assert abs(inside_joint - 0.99) <= tol
    with pytest.raises(ConfigError, match="tube_quantile"):
        replace_path(SCENARIO.controller, "estimation.tube_quantile", "joint")


def test_odometry_noise_enters_R_and_the_jump_threshold():
    from flightctl import estimation

    noise = np.array([0.002, 0.01, 0.001, 0.01])
    plain = _estimator()
    noisy = ParameterEstimator(VEHICLE, DT, DELTA, EstimationConfig(enabled=True),
                               odometry_noise_std=noise)
    per_component = np.repeat(noise, [3, 3, 4, 3])
    np.testing.assert_allclose(1 / noisy.inv_noise, 1 / plain.inv_noise
                               + estimation.ODOMETRY_NOISE_GAIN * per_component**2)
    assert noisy.jump_threshold == pytest.approx(
        plain.jump_threshold * 2 / estimation.ODOMETRY_NOISE_GAIN)
    with pytest.raises(ConfigError, match="noise_std"):
        ParameterEstimator(VEHICLE, DT, DELTA, EstimationConfig(enabled=True),
                           odometry_noise_std=[-1, 0, 0, 0])


def _stepwise_update(est, gn, glr, window, x, u, x_next, dt, u_prev=None, switch_s=0.0):
    """The update as a sequence of separate steps in Python (the route the compiled
    `ekf_update` replaces): Gauss-Newton with step halving on `gauss_newton_step`, the
    jump test's window, the numpy projection. Returns (p_hat, P, statistic)."""
    from flightctl.estimation import MAX_HALVINGS, STEP_TOL_STD

    extra = [] if u_prev is None else [u_prev, switch_s, est._switched.timing_var[0]]
    h = dt - switch_s
    P = est.covariance + np.diag(np.diag(est.random_walk_rate) * dt)
    p0 = est.p_hat.copy()

    def call(p_i):
        out = gn(x, u, x_next, p_i, p0, P, est.inv_noise, h, *extra)
        return [np.array(o, dtype=float).squeeze() for o in out]

    delta, P_new, cost, J, P_inv, _nu = call(p0)
    p_i = p0.copy()
    for iteration in range(est.config.iterations):
        small = np.all(np.abs(delta) <= STEP_TOL_STD * np.sqrt(np.diag(P_new)))
        if small or iteration == est.config.iterations - 1:
            p_i = p_i + delta
            break
        for _ in range(MAX_HALVINGS):
            cand = call(p_i + delta)
            if cand[2] <= cost:
                break
            delta = 0.5 * delta
        else:
            break
        p_i, cost = p_i + delta, cand[2]
        delta, P_new, J = cand[0], cand[1], cand[3]
    step = p_i - p0
    window.append((P_inv @ step, P_inv @ P_new @ J))
    del window[:-est.config.jump_window]
    g = sum(w[0] for w in window)
    info = sum(w[1] for w in window)
    statistic = float(glr(g, info))
    P_next = P_new
    if statistic > est.jump_threshold:
        P_next = est.prior_covariance
        window.clear()
    return est.project(p0 + step, P_new), P_next, statistic


def test_compiled_update_matches_the_stepwise_filter():
    """One compiled call per update against the same filter run step by step in Python
    (CasADi's virtual machine, numpy projection and window), on held and delayed-command
    samples with a payload change, and against projections that bind."""
    from flightctl.estimation import gauss_newton_step, glr_statistic

    est = _estimator(payload_mass_range_kg=(0.0, 0.32), com_bound_m=(0.04, 0.1, 0.1))
    held, switched = gauss_newton_step(VEHICLE), gauss_newton_step(VEHICLE, switched=True)
    glr = glr_statistic()
    rng = np.random.default_rng(11)
    window, x = [], hover_state([0.0, 0.0, 1.0])
    u_last = _stabiliser(x, P_TRUE, rng)
    plant = OneStepModel(VEHICLE, DT)
    std = 1 / np.sqrt(est.inv_noise)
    jumps = 0
    for k in range(80):
        p = P_TRUE if k < 40 else P_TRUE + np.array([0.02, 0.0, 0.0, 0.12])
        u = _stabiliser(x, p, rng, tilt_rad=_rocking(k))
        plant(x, u, p)
        x_next = plant.x_next + 0.3 * std * rng.normal(size=13)
        if k % 3 == 2:      # the command arrived 6 ms late, the sample is 25 ms
            expected = _stepwise_update(est, switched, glr, window, x, u, x_next, 0.025,
                                        u_last, 0.006)
            result = est.update(x, u, x_next, 0.025, u_last, 0.006)
        else:
            expected = _stepwise_update(est, held, glr, window, x, u, x_next, DT)
            result = est.update(x, u, x_next)
        jumps += result.jump_detected
        np.testing.assert_allclose(est.p_hat, expected[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(est.covariance, expected[1], rtol=1e-9, atol=1e-18)
        assert result.jump_statistic == pytest.approx(expected[2], rel=1e-8, abs=1e-9)
        x, u_last = x_next, u
    assert jumps >= 1 and np.isclose(est.p_hat[3], 0.32)   # the change fired, the bound held


def test_compiled_projection_against_the_numpy_one():
    from flightctl.estimation import projection

    est = _estimator()
    project = projection()
    rng = np.random.default_rng(12)
    bound = 0
    for _ in range(300):
        A = rng.normal(size=(4, 4))
        P = A @ A.T * np.diag([0.05, 0.05, 0.05, 0.3]) ** 2 + 1e-6 * np.eye(4)
        p = est.p_nominal + rng.normal(size=4) * np.array([0.15, 0.15, 0.15, 0.8])
        q = np.array(project(p, P, est.lower, est.upper)).ravel()
        ref = est.project(p, P)
        bound += not np.allclose(ref, p)
        np.testing.assert_allclose(q, ref, rtol=0, atol=1e-12)
    assert bound > 100          # most cases bind one coordinate or more


@pytest.mark.slow
def test_adaptive_st_mpc_has_the_lowest_peak_deviation_at_the_box_corner():
    # issue 13 Sect. 3 on the worst grid point of track-A (the box corner; its peak is at
    # the first corner, 0.46 s): deviation from each variant's own nominal flight, as
    # Table V. ST-MPC's first QP from the tightened problem (initial_tube_iterations) is
    # what puts it below ST-MPC-LQR and zoRO (docs/results/estimation/initial-tubes).
    sc = dataclasses.replace(SCENARIO, duration_s=1.0)
    dp = np.array([0.04, -0.04, 0.02, 0.1])

    def peak(kind, **overrides):
        runs = [fly(sc, make_controller(kind, sc, **{"estimation.enabled": True, **overrides}),
                    dp=d) for d in (None, dp)]
        assert all(r.success for r in runs)
        return np.linalg.norm(np.asarray(runs[1].r) - np.asarray(runs[0].r), axis=1).max()

    st_mpc = peak("st-mpc")
    others = {kind: peak(kind) for kind in ("mpc", "st-mpc-lqr", "zoro")}
    assert all(st_mpc < value for value in others.values()), (st_mpc, others)
    assert st_mpc < peak("st-mpc", initial_tube_iterations=0) - 1e-3
