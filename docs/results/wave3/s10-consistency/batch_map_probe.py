"""Diagnostic: would relinearising the whole window repair the noisy transient? On the
test's full-prior flights (tests/test_estimation_closed_loop.py: same dp, same noise
seeds), the batch MAP estimate of (x_0, p) from all state estimates y_0..y_k of the first
k = 25 cycles, with the commands sent, through the controller's RK4 model (its own error,
~1e-7, neglected against the noise): minimise
sum_j |y_j - x_j(x_0, p)|^2_Sigma^-1 + |p - p_c|^2_P0^-1 by Gauss-Newton to convergence,
and its Laplace covariance (J' W J)^-1 at the optimum. Its NEES at k = 5, 10, 25 against
the filter's (the filter in the same flights) and the band.

    PYTHONPATH=<tree>:<tree>/tests python batch_map_probe.py
"""

import casadi as ca
import numpy as np
import test_estimation_closed_loop as t
from scipy.stats import chi2

from flightctl import make_controller
from flightctl.estimation import make_estimator
from flightctl.model import continuous_dynamics, rk4
from sitl.closed_loop import fly

K = 25
CHECK = (5, 10, 25)
sc = t.SCENARIO
vehicle = sc.vehicle
step = None
sigma = np.repeat(np.square(t.NOISE), [3, 3, 4, 3])


def predictions(period):
    """(x0, p, U (4 x K)) -> X (13 x K+1): the model's trajectory."""
    f = rk4(continuous_dynamics(vehicle), period, 1, "F")
    x0, p, U = ca.MX.sym("x0", 13), ca.MX.sym("p", 4), ca.MX.sym("U", 4, K)
    xs, x = [x0], x0
    for j in range(K):
        x = f(x, U[:, j], p)
        xs.append(x)
    X = ca.horzcat(*xs)
    z = ca.vertcat(x0, p)
    return ca.Function("traj", [z, U], [X, ca.jacobian(ca.vec(X), z)])


def batch_map(traj, Y, U, p_c, P0, k):
    """Gauss-Newton on (x0, p) with the first k + 1 estimates."""
    z = np.r_[Y[:, 0], p_c]
    w_y = np.tile(1 / sigma, K + 1).reshape(K + 1, 13).T          # (13, K+1)
    mask = np.zeros((13, K + 1))
    mask[:, :k + 1] = 1.0
    P0i = np.linalg.inv(P0)
    for _ in range(30):
        X, J = traj(z, U)
        X, J = np.array(X), np.array(J)
        Yal = Y.copy()
        flip = np.sum(Y[6:10] * X[6:10], axis=0) < 0
        Yal[6:10, flip] *= -1
        r = (Yal - X).reshape(-1, order="F")
        w = (w_y * mask).reshape(-1, order="F")
        H = J.T @ (w[:, None] * J)
        g = J.T @ (w * r)
        H[13:, 13:] += P0i
        g[13:] -= P0i @ (z[13:] - p_c)
        dz = np.linalg.solve(H, g)
        z = z + dz
        if np.max(np.abs(dz[13:]) / np.sqrt(np.diag(P0))) < 1e-8:
            break
    return z[13:], np.linalg.inv(H)[13:, 13:]


def main():
    lo, hi = chi2.ppf([0.025, 0.975], 4 * t.RUNS) / t.RUNS
    rng = np.random.default_rng(1)
    rows = []
    traj = None
    for i in range(t.RUNS):
        ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True})
        cc = ctrl.scenario.controller
        delta = np.array(cc.param_deviation_max)
        while True:
            dp = rng.normal(0.0, delta)
            if np.all(np.abs(dp) <= delta):
                break
        ctrl.use_estimator(make_estimator(vehicle, ctrl.period_s, cc.param_deviation_max,
                                          cc.estimation, odometry_noise_std=t.NOISE))
        noisy = t._odometry(np.random.default_rng(1 * 1000 + i))
        ys, filt = [], []
        p_c = np.array(vehicle.nominal_params)
        p_true = p_c + dp

        def measure(x, ys=ys, noisy=noisy):
            y = noisy(x)
            ys.append(y)
            return y

        def on_cycle(tt, x, u, c, filt=filt, p_true=p_true):
            e = c.estimator.p_hat - p_true
            filt.append(float(e @ np.linalg.solve(c.estimator.covariance, e)))

        res = fly(sc, ctrl, dp=dp, measure=measure, on_cycle=on_cycle)
        if traj is None:
            traj = predictions(ctrl.period_s)
        Y, U = np.array(ys[:K + 1]).T, np.array(res.u[:K]).T
        P0 = ctrl.estimator.prior_covariance
        row = []
        for k in CHECK:
            p_map, C = batch_map(traj, Y, U, p_c, P0, k)
            e = p_map - p_true
            row.append((filt[k], float(e @ np.linalg.solve(C, e))))
        rows.append(row)
        print(f"flight {i}: (filter, batch MAP) NEES at k = {CHECK}: "
              f"{[(round(a, 1), round(b, 1)) for a, b in row]}", flush=True)
    rows = np.array(rows)          # (runs, checks, 2)
    print(f"band of the mean [{lo:.2f}, {hi:.2f}]")
    for j, k in enumerate(CHECK):
        c99 = chi2.ppf(0.99, 4)
        print(f"k = {k}: mean NEES filter {rows[:, j, 0].mean():.2f}, batch MAP "
              f"{rows[:, j, 1].mean():.2f}; outside c P: filter "
              f"{np.mean(rows[:, j, 0] > c99):.2f}, batch {np.mean(rows[:, j, 1] > c99):.2f}")


if __name__ == "__main__":
    main()
