"""Closed-loop NEES of the parameter estimator (issue 13, Sect. 4: consistency), and what
the innovations really are.

For each flight (scenario, controller kind, dp, variant, odometry noise or none) this
records per cycle the full normalised estimation error squared e' P^-1 e (4 dof; e the
estimate's error against the plant's p, P the filter's covariance of p, after the samples
up to that cycle), and after the flight the one-step prediction error of the controller's
model at the TRUE p, nu_k = x_{k+1} - f(x_k, u_k, p_true) (the sim's model error: RK4
over one period against the plant's 8 substeps with renormalisation; x the plant's true
states), per block (r, v, q, w): its RMS and lag-1 autocorrelation. One JSON line per
flight, appended to OUT.

    PYTHONPATH=<tree> python nees_closed_loop.py OUT SCENARIO KIND POINTS VARIANT [NOISE]

POINTS: a JSON file of [[name, gx, gy, gz, mp], ...] or 'prior:N:SEED[:SCALE]' (N draws
from N(0, diag((SCALE Delta p_max)^2)), truncated to that box: the estimator's prior when
`estimation.prior_std_factor` is SCALE, default 1). VARIANT: a JSON dict of
controller settings (e.g. '{"estimation.innovation_std": [1e-7, 3e-6, 5e-8, 2e-7]}').
NOISE: four odometry noise stds (POS m, VEL m/s, QUAT, RATE rad/s) as `flightctl sitl
--noise`: the controller gets y = x + n (the quaternion renormalised) and the estimator
is told the noise, so `make_estimator` builds the joint filter.
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from flightctl.controllers import make_controller
from flightctl.estimation import BLOCKS, OneStepModel, innovation, make_estimator
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly

FULL_COVARIANCE_CYCLES = 60   # the full P of p is recorded for the first cycles only


def odometry_noise(sigma, rng):
    scale = np.repeat(np.asarray(sigma, dtype=float), [3, 3, 4, 3])

    def measure(x):
        y = x + rng.normal(0.0, 1.0, 13) * scale
        y[6:10] /= np.linalg.norm(y[6:10])
        return y
    return measure


def points_of(spec: str, delta: np.ndarray):
    if spec.startswith("prior:"):
        _, n, seed, *scale = spec.split(":")
        delta = delta * float(scale[0]) if scale else delta
        rng = np.random.default_rng(int(seed))
        out = []
        for i in range(int(n)):
            while True:
                dp = rng.normal(0.0, delta)
                if np.all(np.abs(dp) <= delta):
                    break
            out.append([f"prior{seed}-{i}", *dp.tolist()])
        return out
    return json.load(open(spec))


def flight(sc, kind, dp, variant, noise, seed):
    ctrl = make_controller(kind, sc, **{"estimation.enabled": True, **variant})
    measure = None
    if noise is not None:
        cc = ctrl.scenario.controller
        ctrl.use_estimator(make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max,
                                          cc.estimation, odometry_noise_std=noise))
        measure = odometry_noise(noise, np.random.default_rng(seed))
    p_true = np.array(sc.vehicle.nominal_params) + np.asarray(dp)
    nees, err, std, pull, cov = [], [], [], [], []
    est = ctrl.estimator
    pull0 = np.linalg.solve(est.prior_covariance, est.p_nominal - p_true)

    def on_cycle(t, x, u, c):
        e = c.estimator.p_hat - p_true
        P = c.estimator.covariance
        nees.append(float(e @ np.linalg.solve(P, e)))
        err.append(e.tolist())
        std.append(np.sqrt(np.diag(P)).tolist())
        # the prior's pull alone: the error of the linear MAP estimate from exact data,
        # P_k P_0^-1 (p_0 - p_true); its NEES, e_pull' P_k^-1 e_pull
        e_pull = P @ pull0
        pull.append(float(e_pull @ pull0))
        if len(cov) < FULL_COVARIANCE_CYCLES:
            cov.append(P.tolist())

    res = fly(sc, ctrl, dp=np.asarray(dp, float), measure=measure, on_cycle=on_cycle)
    model = OneStepModel(sc.vehicle, ctrl.period_s)
    nus = []
    for k in range(len(res.t) - 1):
        model(res.x[k], np.clip(res.u[k], sc.vehicle.input_min, sc.vehicle.input_max), p_true)
        nus.append(innovation(res.x[k + 1], model.x_next))
    nus = np.array(nus)
    rms, lag1 = [], []
    for b in BLOCKS:
        v = nus[:, b]
        rms.append(float(np.sqrt(np.mean(v**2))))
        a, c = v[:-1].ravel(), v[1:].ravel()
        lag1.append(float(np.dot(a, c) / max(np.sqrt(np.dot(a, a) * np.dot(c, c)), 1e-300)))
    return res, nees, err, std, rms, lag1, nus, pull, cov


def main():
    out, sc_name, kind, spec, variant = sys.argv[1:6]
    noise = json.loads(sys.argv[6]) if len(sys.argv) > 6 else None
    variant = json.loads(variant)
    sc = load_scenario(sc_name)
    delta = np.array(sc.controller.param_deviation_max)
    for i, (name, *dp) in enumerate(points_of(spec, delta)):
        start = time.time()
        res, nees, err, std, rms, lag1, nus, pull, cov = flight(sc, kind, dp, variant, noise,
                                                                 100 + i)
        rec = dict(scenario=sc_name, kind=kind, point=name, dp=dp, variant=variant,
                   noise=noise, success=bool(res.success), nees=[round(v, 6) for v in nees],
                   nees_prior_pull=[round(v, 6) for v in pull], covariance=cov,
                   jumps=(res.estimation or {}).get("jumps"),
                   err=err, std=std, model_error_rms=rms, model_error_lag1=lag1,
                   model_error_max=[float(np.abs(nus[:, b]).max()) for b in BLOCKS],
                   wall_s=round(time.time() - start, 1), load=os.getloadavg()[0])
        with open(out, "a") as f:
            f.write(json.dumps(rec) + "\n")


if __name__ == "__main__":
    main()
