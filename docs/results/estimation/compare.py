"""Three estimators of p = (gx, gy, gz, m_p) on the same data: accuracy, consistency, cost.

* iekf  the iterated EKF of flightctl.estimation (random walk, Gauss-Newton with halving);
* ekf   the same filter with one linearisation per sample (iterations = 1);
* rls   recursive least squares with exponential forgetting (lambda = 0.995, P / lambda
        instead of the random walk), one linearisation per sample;
* mhe   moving-horizon least squares: Gauss-Newton (2 iterations per cycle, warm started)
        over the last 25 samples plus the prior at p_c, through one mapped compiled call.

Data sets, each fed identically to every estimator:
  A. the controller's own model as plant with additive noise of exactly the assumed
     covariance, p drawn from the prior (30 runs x 3 s): NEES consistency, accuracy;
  B. closed-loop track-A flights with the real plant (finer integrator), standard MPC
     without estimation, three grid points, recorded (x_k, u_k): convergence time;
  C. B's first point with the payload dropped at 4 s (dp_at): re-convergence.

Run:  nice -n 19 python docs/results/estimation/compare.py  (writes comparison.md/.json)
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.stats import chi2

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))
sys.path.insert(0, str(HERE.parents[2] / "tests"))

from flightctl import codegen, make_controller  # noqa: E402
from flightctl.config import EstimationConfig  # noqa: E402
from flightctl.estimation import (  # noqa: E402
    ParameterEstimator,
    innovation,
    param_step,
)
from flightctl.scenario import load_scenario  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

SCENARIO = load_scenario("track-A")
V, DT = SCENARIO.vehicle, SCENARIO.controller.dt_s
DELTA = np.array(SCENARIO.controller.param_deviation_max)
TOL = np.array([0.005, 0.005, np.inf, 0.02])   # the convergence tolerance


class RLS(ParameterEstimator):
    """Exponential forgetting instead of the random walk; one linearisation per sample."""

    forgetting = 0.995

    def update(self, x, u, x_next):
        self.process_noise = self.covariance * (1 / self.forgetting - 1)
        return super().update(x, u, x_next)


class MHE:
    """min_p sum_window |x_{j+1} - f(x_j, u_j, p)|^2_R^-1 + |p - p_c|^2_P0^-1."""

    def __init__(self, window=25, iterations=2):
        mapped = param_step(V, DT).map(window)
        args = mapped.mx_in()
        fn = ca.Function("mhe_window", args, mapped(*args))
        self.call = codegen.BufferedCall(codegen.compile_functions(
            [fn], f"mhe_{V.name}_{window}", "the MHE window")["mhe_window"])
        self.X, self.U, self.P = self.call.inputs
        self.window, self.iterations = window, iterations
        base = ParameterEstimator(V, DT, DELTA, EstimationConfig(enabled=True))
        self.inv_noise, self.prior_info = base.inv_noise, np.linalg.inv(base.prior_covariance)
        self.p_nominal, self.lower, self.upper = base.p_nominal, base.lower, base.upper
        self.reset()

    def reset(self):
        self.p_hat = self.p_nominal.copy()
        self.xs, self.us, self.xn = [], [], []
        self.covariance = np.linalg.inv(self.prior_info)

    def update(self, x, u, x_next):
        self.xs.append(x)
        self.us.append(u)
        self.xn.append(x_next)
        if len(self.xs) > self.window:
            del self.xs[0], self.us[0], self.xn[0]
        n = len(self.xs)
        self.X[:n], self.U[:n] = self.xs, self.us
        self.X[n:], self.U[n:] = self.xs[-1], self.us[-1]     # padding, weight 0 below
        xn = np.array(self.xn)
        for _ in range(self.iterations):
            self.P[:] = self.p_hat
            self.call()
            pred, Mt = self.call.outputs
            M = Mt.reshape(self.window, 4, 13).transpose(0, 2, 1)[:n]
            nu = np.array([innovation(a, b) for a, b in zip(xn, pred[:n], strict=True)])
            RM = M * self.inv_noise[None, :, None]
            H = self.prior_info + np.einsum("kxi,kxj->ij", M, RM)
            g = np.einsum("kxi,kx->i", RM, nu) - self.prior_info @ (self.p_hat - self.p_nominal)
            self.p_hat = np.clip(self.p_hat + np.linalg.solve(H, g), self.lower, self.upper)
        self.covariance = np.linalg.inv(H)
        return None


def make(name, drift=True):
    """`drift=False`: no random walk, the matched model of data set A (p constant)."""
    if name == "mhe":
        return MHE()
    walk = {} if drift else {"random_walk": (0.0, 0.0, 0.0, 0.0)}
    cfg = EstimationConfig(enabled=True, iterations=1 if name != "iekf" else 8, **walk)
    est = (RLS if name == "rls" else ParameterEstimator)(V, DT, DELTA, cfg)
    est.jump_threshold = np.inf           # the comparison is about tracking, not detection
    return est


NAMES = ("iekf", "ekf", "rls", "mhe")


def dataset_a(runs=30, steps=150, seed=1):
    from test_estimation import _fly_model
    rng = np.random.default_rng(seed)
    base = make("iekf")
    std = 1 / np.sqrt(base.inv_noise)
    out = []
    for _ in range(runs):
        while True:
            p = base.p_nominal + rng.normal(size=4) * np.sqrt(np.diag(base.prior_covariance))
            if np.all(p > base.lower) and np.all(p < base.upper):
                break
        samples = []

        class Recorder:
            def update(self, x, u, xn, samples=samples):
                samples.append((x.copy(), u.copy(), xn.copy()))
                return type("R", (), {"jump_detected": False})()

        _fly_model(Recorder(), lambda k, p=p: p, steps, rng, noise_std=std)
        out.append((p, samples))
    return out


def dataset_b(points, dp_at_s=0.0):
    out = []
    for dp in points:
        ctrl = make_controller("mpc", SCENARIO)
        res = fly(SCENARIO, ctrl, dp=np.array(dp), dp_at_s=dp_at_s)
        p_true = [np.array(V.nominal_params) + (np.array(dp) if t >= dp_at_s else 0)
                  for t in res.t[:-1]]
        samples = [(res.x[k], res.u[k], res.x[k + 1]) for k in range(len(res.t) - 1)]
        out.append((p_true, samples))
    return out


def run(est, p_true, samples):
    est.reset()
    errors, nees, times = [], [], []
    for k, (x, u, xn) in enumerate(samples):
        t0 = time.perf_counter()
        est.update(x, u, xn)
        times.append(time.perf_counter() - t0)
        p = p_true[k] if isinstance(p_true, list) else p_true
        e = est.p_hat - p
        errors.append(e)
        nees.append(float(e @ np.linalg.solve(est.covariance, e)))
    return np.array(errors), np.array(nees), np.array(times)


def converged_at(errors, start=0):
    """First sample index >= start from which |error| <= TOL holds to the end."""
    ok = np.all(np.abs(errors) <= TOL, axis=1)
    bad = np.where(~ok[start:])[0]
    if len(bad) == 0:
        return start
    return None if bad[-1] + start + 1 >= len(ok) else start + bad[-1] + 1


def main():
    report = {"load": os.getloadavg(), "estimators": {}}
    data_a = dataset_a()
    points = [(0.04, -0.04, 0.02, 0.1), (-0.04, 0.02, -0.02, -0.1), (0.02, 0.04, 0.0, 0.06)]
    data_b = dataset_b(points)
    data_c = dataset_b([(0.0, 0.0, 0.0, -0.1)], dp_at_s=4.0)
    for name in NAMES:
        est = make(name, drift=False)
        r = {}
        nees_a, err_a, t_all = [], [], []
        for p, samples in data_a:
            e, n, t = run(est, p, samples)
            nees_a.append(n)
            err_a.append(e)
            t_all.append(t)
        nees_a = np.array(nees_a)
        lo, hi = chi2.ppf([0.025, 0.975], 4 * len(data_a)) / len(data_a)
        m = nees_a.mean(axis=0)
        err_a = np.array(err_a)
        r["A_nees_mean"] = float(m.mean())
        r["A_nees_inside_95"] = float(np.mean((m >= lo) & (m <= hi)))
        r["A_rmse_normalised_last_1s"] = float(np.sqrt(np.mean((err_a[:, -50:] / DELTA) ** 2)))
        est = make(name)
        conv = []
        for p_true, samples in data_b:
            e, _, t = run(est, p_true, samples)
            t_all.append(t)
            k = converged_at(e)
            conv.append(None if k is None else (k + 1) * DT)
            r.setdefault("B_final_error", []).append(e[-1].tolist())
        r["B_convergence_s"] = conv
        e, _, t = run(est, *data_c[0])
        t_all.append(t)
        k = converged_at(e, start=int(round(4.0 / DT)))
        r["C_reconvergence_s"] = None if k is None else (k + 1) * DT - 4.0
        t_all = np.concatenate(t_all) * 1e3
        r["cost_ms_median"] = float(np.median(t_all))
        r["cost_ms_p99"] = float(np.percentile(t_all, 99))
        report["estimators"][name] = r
        print(name, json.dumps(r), flush=True)
    report["chi2_band_A"] = [float(lo), float(hi)]
    (HERE / "comparison.json").write_text(json.dumps(report, indent=1))
    lines = ["# Estimator comparison (docs/results/estimation/compare.py)", "",
             f"Machine load during the run (1, 5, 15 min): {report['load']}", "",
             "| estimator | A: mean NEES (4 = consistent) | A: share of samples in the 95 % "
             "band | A: RMSE/Delta, last 1 s | B: convergence s (3 grid points) | C: "
             "re-convergence after a 0.1 kg drop, s | cost ms median | p99 |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in report["estimators"].items():
        conv = ", ".join("never" if c is None else f"{c:.2f}" for c in r["B_convergence_s"])
        rc = "never" if r["C_reconvergence_s"] is None else f"{r['C_reconvergence_s']:.2f}"
        lines.append(f"| {name} | {r['A_nees_mean']:.2f} | {100 * r['A_nees_inside_95']:.0f} % "
                     f"| {r['A_rmse_normalised_last_1s']:.4f} | {conv} | {rc} | "
                     f"{r['cost_ms_median']:.3f} | {r['cost_ms_p99']:.3f} |")
    lines += ["", "A uses the matched model (no random walk; RLS keeps its forgetting, which "
              "is its design); B and C the deployed defaults.",
              f"95 % band of the run-averaged NEES (A, {len(data_a)} runs): "
              f"[{lo:.2f}, {hi:.2f}]. C is without the payload-change test (it measures the "
              "filter alone); with the test, see track_a_points.md."]
    (HERE / "comparison.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
