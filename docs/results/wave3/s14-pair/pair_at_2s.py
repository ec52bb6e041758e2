"""The setting the three offline studies of this folder share (adaptive_tube.py,
analytic_g.py, learning_gain.py): adaptive ST-MPC with the pair on track-A, the plan at
k0 = 2 s (tests/test_coverage.py's estimator-on case), the estimate p_hat(k0) and W(k0) of
the nominal flight, and `samples` dp in W(k0)'s ellipsoid as the coverage Monte Carlo draws
them (parameter_samples, seed 0)."""
import dataclasses
from types import SimpleNamespace

import numpy as np

import flightctl
from flightctl import make_controller
from flightctl.coverage import parameter_samples
from sitl.closed_loop import fly

PAIR = {"estimation.enabled": True, "estimation.first_sample_feedback": "model",
        "estimation.exact_sample_noise": "model_error_std"}


def pair_at_2s(samples: int) -> SimpleNamespace:
    probe = make_controller("st-mpc", flightctl.load_scenario("track-A"), **PAIR)
    sc = probe.scenario
    N, period = probe.N, probe.period_s
    k0 = int(round(2.0 / period))
    assert sc.controller.tube_alignment == "index"  # the tubes of the plan at k0: cycle k0's
    short = dataclasses.replace(sc, duration_s=(k0 + N + 1) * period)
    series = fly(short, probe).estimation["series"]
    p_hat0 = np.array(series["p_hat"][k0])
    W = np.array(series["param_weight"][k0])
    lam, V = np.linalg.eigh(0.5 * (W + W.T))
    dps = parameter_samples(np.ones(4), samples, 0) @ (V * np.sqrt(np.maximum(lam, 0))).T
    return SimpleNamespace(probe=probe, sc=sc, N=N, period=period, k0=k0, short=short,
                           dp_at_s=(k0 - 0.5) * period, series=series, p_hat0=p_hat0, W=W,
                           dps=dps, shift=p_hat0 - np.array(sc.vehicle.nominal_params))
