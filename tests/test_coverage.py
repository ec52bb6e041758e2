"""Tube coverage, Monte Carlo (`flightctl.coverage`): do the input tubes predicted at one
cycle contain the real closed-loop input deviations caused by parameter errors in E_p?

Cycle k0: track-A, t = 2.0 s (k0 = 100). The start-up saturation is over by t ~ 0.25 s and
the drone cruises the first segment; the first corner ((2, 0, 1.6), a 90 deg turn combined
with the change from climb to descent) is reached at t = 2.088 s, so the horizon
[2.0, 2.5] s of the plan made at k0 contains the corner: commands swing between 0.48 and
0.93 there, the most aggressive stretch of the first half of the flight.

The judge is the plant: each sample is a real closed-loop flight with the perturbed true
parameters, and the tubes are those the controller predicted before it saw any of it.
The default `tube_gains` must cover the whole horizon (stages 1..N-1), not only its head:
with the paper's future gains the tail collapses (README, docs/results/coverage).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import flightctl
from flightctl.coverage import HISTORY_ATOL, measure_coverage, parameter_samples

AT_S = 2.0
MIN_WHOLE_HORIZON = 0.95
MIN_STAGE_FAST = 0.85    # 9 samples x 4 rotors = 36 entries per stage
MIN_STAGE = 0.90


def test_parameter_samples_lie_in_the_ellipsoid_a_third_on_its_boundary():
    dp_max = np.array([0.04, 0.04, 0.02, 0.1])
    dps = parameter_samples(dp_max, 30, seed=3)
    level = np.einsum("sp,p,sp->s", dps, 1 / dp_max**2, dps)
    assert np.all(level <= 1 + 1e-12)
    assert np.sum(np.isclose(level, 1.0)) == 10
    assert np.all(level[10:] < 1 - 1e-9)


def _check(result, min_stage):
    N = len(result.per_stage)
    assert result.failed == 0
    assert result.per_stage[0] == 1.0 and result.rho_max[0] == 0.0   # rho_0 = 0
    assert result.overall >= MIN_WHOLE_HORIZON, result.overall
    assert result.per_stage[1:].min() >= min_stage, result.per_stage
    # not vacuous: the tubes are not far larger than every deviation, head and tail
    ratio = result.deviation_max[1:] / result.rho_max[1:]
    assert ratio[:N // 2].max() >= 0.5 and ratio[N // 2:].max() >= 0.5, ratio


# The default settings at AT_S on track-A; remark3: own-stage (issue 14's candidate
# default) on track-B at 3 s, where it differs from the default: there the default's
# stage 1 is covered in 78 % of the fast entries (81 % of 50 samples,
# docs/results/tube_gains.md), own-stage's in 92 %.
SETTINGS = pytest.mark.parametrize("case, at_s, overrides", [
    ("track-A", AT_S, {}), ("track-B", 3.0, {})],
    ids=["default-track-A", "default-track-B"])


@SETTINGS
def test_tubes_cover_the_whole_horizon_fast(case, at_s, overrides):
    sc = flightctl.load_scenario(case)
    r = measure_coverage(sc, "st-mpc", at_s, samples=9, nominal_rmse=False, **overrides)
    print(f"\n{r.tube_gains} {overrides}: whole horizon {r.overall:.3f}, worst stage "
          f"{r.per_stage[1:].min():.3f}")
    _check(r, MIN_STAGE_FAST)


@pytest.mark.slow
@SETTINGS
def test_input_tubes_cover_monte_carlo_deviations(case, at_s, overrides):
    from flightctl.coverage import format_coverage

    sc = flightctl.load_scenario(case)
    r = measure_coverage(sc, "st-mpc", at_s, samples=50, nominal_rmse=False, **overrides)
    print("\n" + format_coverage(r))
    _check(r, MIN_STAGE)


def test_coverage_command_rejects_bad_input_with_one_line(capsys):
    from flightctl.cli import main

    assert main(["coverage", "--scenario", "track-A", "--at", "11.9", "--samples", "1"]) == 2
    err = capsys.readouterr().err
    assert "--at" in err and "allowed" in err
    assert main(["coverage", "--scenario", "track-A", "--at", "2", "--samples", "0"]) == 2
    assert main(["coverage", "--scenario", "track-A", "--at", "2",
                 "--set", "tube_gains=forever"]) == 2
    assert "tube_gains" in capsys.readouterr().err
    # an argument error is exit 2 with one line too (main returns the code)
    assert main(["coverage", "--scenario", "track-A", "--at", "2", "--controller", "mpc"]) == 2


def _check_estimated(result, min_head_stage):
    N = len(result.per_stage)
    assert result.failed == 0
    assert result.per_stage[0] == 1.0 and result.rho_max[0] == 0.0
    assert result.per_stage[1:N // 2 + 1].min() >= min_head_stage, result.per_stage
    assert result.head >= MIN_STAGE, result.head
    ratio = result.deviation_max[1:] / result.rho_max[1:]
    assert ratio[:N // 2].max() >= 0.5, ratio     # not vacuous


# s12-trackB's pair: R at the model's own one-step error, so W(k0) is tiny (sqrt eig
# 8e-8..2e-5) and a rollout's estimator learns 10-26 % of its dp by stages 1-4
PAIR = {"estimation.first_sample_feedback": "model",
        "estimation.exact_sample_noise": "model_error_std"}
ESTIMATED = pytest.mark.parametrize("overrides", [{}, PAIR], ids=["default", "pair"])


def test_shrunk_tubes_cover_the_deviations_the_estimate_allows_fast():
    # issue 13: with the estimator on, the tubes are sized by its W(k0), far smaller than
    # the prior box; they must still cover the closed-loop deviations of p inside W(k0)
    # under the model of the plan at k0 (the rollouts' estimators held from there)
    from flightctl.coverage import measure_coverage_estimated

    sc = flightctl.load_scenario("track-A")
    r = measure_coverage_estimated(sc, "st-mpc", AT_S, samples=9)
    prior = measure_coverage(sc, "st-mpc", AT_S, samples=1, nominal_rmse=False)
    assert r.rho_max[1:].max() < 0.5 * prior.rho_max[1:].max()    # the tubes did shrink
    _check_estimated(r, MIN_STAGE_FAST)


def test_a_held_estimate_keeps_the_model_and_w_and_changes_nothing_before():
    # what the held rollouts rest on: after hold_estimate the prediction's p_hat and W stay
    # those of the cycle it was called in, while the plant's p has changed, and the flight
    # up to that cycle is the running one's
    from flightctl import make_controller
    from sitl.closed_loop import fly

    sc = flightctl.load_scenario("track-A")
    sc = dataclasses.replace(sc, duration_s=1.0)
    assert make_controller("st-mpc", sc).period_s == 0.02
    dp = np.array([0.02, -0.02, 0.01, 0.05])
    k_hold = 30      # the plant's p changes half a period later, as in the coverage rollouts

    def hold(t, x, u, c):
        if int(round(t / c.period_s)) == k_hold:
            c.hold_estimate()

    runs = [fly(sc, make_controller("st-mpc", sc, **{"estimation.enabled": True}), dp=dp,
                dp_at_s=(k_hold + 0.5) * 0.02, on_cycle=on_cycle) for on_cycle in (None, hold)]
    (running, held) = [np.array(r.estimation["series"]["p_hat"]) for r in runs]
    W_held = np.array(runs[1].estimation["series"]["param_weight"])
    # (two flights agree to round-off, not bit for bit: HISTORY_ATOL)
    assert np.abs(running[:k_hold + 1] - held[:k_hold + 1]).max() <= HISTORY_ATOL
    assert np.abs(runs[0].u[:k_hold + 1] - runs[1].u[:k_hold + 1]).max() <= HISTORY_ATOL
    assert np.all(held[k_hold + 1:] == held[k_hold]) and np.all(W_held[k_hold:] == W_held[k_hold])
    # the running estimator does learn the change the held one ignores
    assert abs(running[-1, 3] - held[-1, 3]) > 0.5 * dp[3], running[-1] - held[-1]


@pytest.mark.slow
@ESTIMATED
def test_shrunk_tubes_cover_monte_carlo_deviations(overrides):
    from flightctl.coverage import format_coverage, measure_coverage_estimated

    sc = flightctl.load_scenario("track-A")
    r = measure_coverage_estimated(sc, "st-mpc", AT_S, samples=50, **overrides)
    print("\n" + format_coverage(r))
    _check_estimated(r, MIN_STAGE)


@pytest.mark.slow
@pytest.mark.parametrize("overrides", [
    {}, pytest.param(PAIR, marks=pytest.mark.xfail(strict=True, reason=(
        "the adaptive closed loop: a rollout's estimator learns its dp over the horizon and "
        "its inputs move with p_hat, which the fixed-model tubes do not contain (stage 4 "
        "89.5 %; held: every stage >= 99 %, docs/results/wave3/s14-pair)")))],
    ids=["default", "pair"])
def test_shrunk_tubes_cover_the_adaptive_closed_loop(overrides):
    # the rollouts' estimators keep running: beyond the tubes' promise, kept where it holds
    from flightctl.coverage import format_coverage, measure_coverage_estimated

    sc = flightctl.load_scenario("track-A")
    r = measure_coverage_estimated(sc, "st-mpc", AT_S, samples=50,
                                   rollout_estimator="running", **overrides)
    print("\n" + format_coverage(r))
    _check_estimated(r, MIN_STAGE)


def test_rollout_estimator_is_checked():
    from flightctl.coverage import measure_coverage_estimated

    with pytest.raises(ValueError, match="rollout_estimator.*held, running"):
        measure_coverage_estimated(flightctl.load_scenario("track-A"), "st-mpc", AT_S,
                                   samples=1, rollout_estimator="frozen")
