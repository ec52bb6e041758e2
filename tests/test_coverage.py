"""Tube coverage, Monte Carlo: do the input tubes predicted at one cycle contain the real
closed-loop input deviations caused by parameter errors inside E_p?

Cycle k0: track-A, t = 2.0 s (k0 = 100). The start-up saturation is over by t ~ 0.25 s and
the drone cruises the first segment; the first corner ((2, 0, 1.6), a 90 deg turn combined
with the change from climb to descent) is reached at t = 2.088 s, so the horizon
[2.0, 2.5] s of the plan made at k0 contains the corner: commands swing between 0.48 and
0.93 there, the most aggressive stretch of the first half of the flight.

All runs share the history up to k0: `fly(..., dp_at_s)` keeps the nominal parameters
until dp_at_s, the controller is deterministic, and the runs are checked to be the same up
to k0 to round-off (a deep copy of a controller is not possible: the compiled CasADi
functions and the ProxQP object do not pickle). dp_at_s = (k0 - 1/2) dt, so the step from
x_k0 to x_k0+1 is the first one flown with p_c + dp: stage i of the plan at k0 is i steps
after the last known-nominal state, which is what the tubes computed at k0 (Pi_0 = 0)
describe.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import flightctl
from sitl.closed_loop import fly

K0 = 100
SAMPLES = 50
MIN_COVERAGE = 0.90


def parameter_samples(dp_max: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """n deviations in E_p = {dp' W^-1 dp <= 1}, W = diag(dp_max^2): the first half on its
    boundary (uniform directions), the rest uniform inside the ellipsoid."""
    rng = np.random.default_rng(seed)
    sigma = rng.standard_normal((n, len(dp_max)))
    sigma /= np.linalg.norm(sigma, axis=1, keepdims=True)
    radius = np.ones(n)
    radius[n // 2:] = rng.uniform(0.0, 1.0, n - n // 2) ** (1.0 / len(dp_max))
    return sigma * radius[:, None] * dp_max


@pytest.mark.slow
def test_input_tubes_cover_monte_carlo_deviations():
    sc = flightctl.load_scenario("track-A")
    N, dt = sc.controller.horizon, sc.controller.dt_s
    dp_max = np.array(sc.controller.param_deviation_max)
    short = dataclasses.replace(sc, duration_s=(K0 + N + 1) * dt)
    dp_at_s = (K0 - 0.5) * dt
    dps = parameter_samples(dp_max, SAMPLES)
    W = np.square(dp_max)
    assert np.all(np.einsum("sp,p,sp->s", dps, 1 / W, dps) <= 1 + 1e-12)
    assert np.sum(np.isclose(np.einsum("sp,p,sp->s", dps, 1 / W, dps), 1.0)) >= SAMPLES // 2

    nominal = fly(short, flightctl.make_controller("st-mpc", sc), dp_at_s=dp_at_s,
                  log_tubes=True)
    assert nominal.success and len(nominal.u) >= K0 + N
    rho = nominal.rho_u[K0]                     # (N, 4): tubes of the plan made at k0
    u_nom = nominal.u[K0:K0 + N]
    assert np.all(rho[0] == 0)

    deviation = np.empty((SAMPLES, N, 4))
    for s, dp in enumerate(dps):
        run = fly(short, flightctl.make_controller("st-mpc", sc), dp=dp, dp_at_s=dp_at_s)
        assert run.success, (dp, run.failure_reason)
        # shared history: the same up to and including the command at k0 (to round-off:
        # with multi-threaded BLAS, summation order varies at 1e-15 between runs)
        np.testing.assert_allclose(run.x[:K0 + 1], nominal.x[:K0 + 1], rtol=0, atol=1e-10)
        np.testing.assert_allclose(run.u[:K0 + 1], nominal.u[:K0 + 1], rtol=0, atol=1e-10)
        assert np.abs(run.x[K0 + 1] - nominal.x[K0 + 1]).max() > 1e-9
        deviation[s] = np.abs(run.u[K0:K0 + N] - u_nom)

    inside = deviation <= rho[None] + 1e-12
    per_stage = inside.mean(axis=(0, 2))
    ratio = deviation / np.maximum(rho[None], 1e-12)
    print(f"\ntube coverage, track-A st-mpc, k0 = {K0} (t = {K0 * dt:.2f} s), "
          f"{SAMPLES} samples in E_p, N = {N}")
    print("stage  rho_max   max|du|  coverage")
    for i in range(N):
        print(f"{i:5d}  {rho[i].max():7.4f}  {deviation[:, i].max():7.4f}  {per_stage[i]:8.2f}")
    head = slice(1, N // 2 + 1)
    head_coverage = inside[:, head].mean()
    head_ratio = ratio[:, head].max()
    print(f"stages 1..{N // 2}: coverage {head_coverage:.3f}, max |du|/rho {head_ratio:.2f}; "
          f"stages {N // 2 + 1}..{N - 1}: coverage {inside[:, N // 2 + 1:].mean():.3f}")
    assert head_coverage >= MIN_COVERAGE
    assert head_ratio >= 0.5, "tubes vacuous: far larger than any deviation"
