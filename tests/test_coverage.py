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

import numpy as np
import pytest

import flightctl
from flightctl.coverage import measure_coverage, parameter_samples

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


def test_shrunk_tubes_cover_the_deviations_the_estimate_allows_fast():
    # issue 13: with the estimator on, the tubes are sized by its W(k0), far smaller than
    # the prior box; they must still cover the closed-loop deviations of p inside W(k0)
    from flightctl.coverage import measure_coverage_estimated

    sc = flightctl.load_scenario("track-A")
    r = measure_coverage_estimated(sc, "st-mpc", AT_S, samples=9)
    prior = measure_coverage(sc, "st-mpc", AT_S, samples=1, nominal_rmse=False)
    assert r.rho_max[1:].max() < 0.5 * prior.rho_max[1:].max()    # the tubes did shrink
    _check_estimated(r, MIN_STAGE_FAST)


@pytest.mark.slow
def test_shrunk_tubes_cover_monte_carlo_deviations():
    from flightctl.coverage import format_coverage, measure_coverage_estimated

    sc = flightctl.load_scenario("track-A")
    r = measure_coverage_estimated(sc, "st-mpc", AT_S, samples=50)
    print("\n" + format_coverage(r))
    _check_estimated(r, MIN_STAGE)
