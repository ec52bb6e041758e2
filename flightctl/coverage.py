"""`flightctl coverage`: do the input tubes of one cycle contain the real closed-loop input
deviations caused by parameter errors inside E_p?

Method (tests/test_coverage.py, issue 14): fly the scenario with the nominal parameters
up to the cycle k0 = round(T / period) and record the radii rho (N, 4) that the plan made
at k0 predicts. Then fly it again once per sample dp in E_p = {dp' W^-1 dp <= 1},
W = diag(dp_max^2) (a third on the boundary, uniform directions; the rest uniform
inside), with the plant switching to p_c + dp at (k0 - 1/2) period, so the step from
x_k0 to x_k0+1 is the first one flown with the error: stage i of the plan at k0 is i steps
after the last known-nominal state, which is what tubes with Pi_0 = 0 describe. An entry
(sample, stage i, rotor j) is covered when |u_{k0+i,j}(dp) - u_{k0+i,j}(0)| <= rho_{i,j}.

The runs share their history up to k0 exactly (the controller is deterministic; checked
to round-off), which replaces a copy of the controller (the compiled CasADi functions and
the ProxQP object do not pickle). Stage 0 has rho_0 = 0 and no deviation by construction;
"whole horizon" below means stages 1..N-1.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

HISTORY_ATOL = 1e-10   # runs agree to this up to k0 (multi-threaded BLAS sums at 1e-15)


def parameter_samples(dp_max, n: int, seed: int = 0, boundary_fraction: float = 1 / 3
                      ) -> np.ndarray:
    """n deviations (n, 4) in E_p: the first round(n * boundary_fraction) on its boundary
    (uniform directions), the rest uniform inside the ellipsoid."""
    dp_max = np.asarray(dp_max, dtype=float)
    rng = np.random.default_rng(seed)
    sigma = rng.standard_normal((n, len(dp_max)))
    sigma /= np.linalg.norm(sigma, axis=1, keepdims=True)
    n_boundary = int(round(n * boundary_fraction))
    radius = np.ones(n)
    radius[n_boundary:] = rng.uniform(0.0, 1.0, n - n_boundary) ** (1.0 / len(dp_max))
    return sigma * radius[:, None] * dp_max


@dataclass
class CoverageResult:
    """Coverage of the tubes of the plan made at cycle k0.

    per_stage (N,) fraction of (sample, rotor) entries covered per stage; rho_max,
    deviation_max (N,) the largest radius and |du| per stage; failed: samples whose flight
    ended before k0 + N (left out)."""

    scenario: str
    controller: str
    tube_gains: str
    at_s: float
    k0: int
    samples: int
    failed: int
    per_stage: np.ndarray
    rho_max: np.ndarray
    deviation_max: np.ndarray
    overall: float          # stages 1..N-1
    head: float             # stages 1..N/2
    tail: float             # stages N/2+1..N-1
    rmse_nominal_m: float   # the whole nominal flight, to the reference
    remark3: str = "all-stages"   # the controller's remark3 setting (flightctl.gains.Remark3)

    def summary(self) -> dict:
        out = dataclasses.asdict(self)
        for k in ("per_stage", "rho_max", "deviation_max"):
            out[k] = getattr(self, k).tolist()
        return out


def measure_coverage(scenario, kind: str, at_s: float, samples: int, seed: int = 0,
                     nominal_rmse: bool = True, **overrides) -> CoverageResult:
    """Coverage at flight time `at_s` of `kind` on `scenario` (overrides as in
    `make_controller`), over `samples` dp in E_p. `nominal_rmse` flies the whole nominal
    flight too for its RMSE to the reference (nan without)."""
    from flightctl import make_controller
    from sitl.closed_loop import fly

    probe = make_controller(kind, scenario, **overrides)
    scenario = probe.scenario   # with the overrides
    N, period = probe.N, probe.period_s
    k0 = int(round(at_s / period))
    if k0 < 1 or (k0 + N) * period > scenario.duration_s + 1e-9:
        raise ValueError(f"--at: {at_s} s leaves no full horizon inside the flight "
                         f"(allowed: {period} to {scenario.duration_s - N * period:.2f} s)")
    short = dataclasses.replace(scenario, duration_s=(k0 + N + 1) * period)
    dp_at_s = (k0 - 0.5) * period
    dps = parameter_samples(scenario.controller.param_deviation_max, samples, seed)

    rmse = (fly(scenario, make_controller(kind, scenario)).rmse_to_reference_m
            if nominal_rmse else float("nan"))
    nominal = fly(short, probe, dp_at_s=dp_at_s, log_tubes=True)
    if len(nominal.u) < k0 + N:
        raise RuntimeError(f"the nominal flight ended at {nominal.t[-1]:.2f} s "
                           f"({nominal.failure_reason}), before {at_s} s + the horizon")
    # the radii that tighten the plan made at k0 around its known start x_k0: time-aligned
    # tubes (tube_alignment: time) were computed in the preparation after k0 - 1, along
    # the stages of that plan from k0 on; index-aligned ones after k0, from its own stages
    aligned = (kind != "zoro" and scenario.controller.tube_alignment == "time")
    rho = nominal.rho_u[k0 - 1 if aligned else k0]
    u_nom = nominal.u[k0:k0 + N]
    deviation = []
    for dp in dps:
        run = fly(short, make_controller(kind, scenario), dp=dp, dp_at_s=dp_at_s)
        if len(run.u) < k0 + N:
            continue
        if (np.abs(run.x[:k0 + 1] - nominal.x[:k0 + 1]).max() > HISTORY_ATOL
                or np.abs(run.u[:k0 + 1] - nominal.u[:k0 + 1]).max() > HISTORY_ATOL):
            raise RuntimeError("the flights do not share their history up to k0: the "
                               "controller is not deterministic")
        deviation.append(np.abs(run.u[k0:k0 + N] - u_nom))
    if not deviation:
        raise RuntimeError("every perturbed flight ended before the end of the horizon")
    dev = np.array(deviation)                     # (S, N, 4)
    inside = dev <= rho[None] + 1e-12
    half = N // 2
    return CoverageResult(
        scenario=scenario.name, controller=kind,
        tube_gains=scenario.controller.tube_gains, at_s=k0 * period, k0=k0,
        samples=len(dev), failed=samples - len(dev),
        per_stage=inside.mean(axis=(0, 2)), rho_max=rho.max(axis=1),
        deviation_max=dev.max(axis=(0, 2)), overall=float(inside[:, 1:].mean()),
        head=float(inside[:, 1:half + 1].mean()), tail=float(inside[:, half + 1:].mean()),
        rmse_nominal_m=rmse, remark3=scenario.controller.remark3)


def format_coverage(r: CoverageResult, per_stage: bool = True) -> str:
    N = len(r.per_stage)
    half = N // 2
    remark3 = "" if r.remark3 == "all-stages" else f" remark3={r.remark3}"
    lines = [f"{r.scenario} / {r.controller} tube_gains={r.tube_gains}{remark3}, "
             f"t = {r.at_s:.2f} s "
             f"(k0 = {r.k0}), {r.samples} samples in E_p"
             + (f" ({r.failed} flights failed, left out)" if r.failed else "")]
    if per_stage:
        lines.append("stage  rho_max  max|du|  coverage")
        lines += [f"{i:5d}  {r.rho_max[i]:7.4f}  {r.deviation_max[i]:7.4f}  "
                  f"{100 * r.per_stage[i]:7.1f} %" for i in range(N)]
    worst = 1 + int(np.argmin(r.per_stage[1:]))
    lines.append(f"stages 1-{half}: {100 * r.head:.1f} %, {half + 1}-{N - 1}: "
                 f"{100 * r.tail:.1f} %, whole horizon 1-{N - 1}: {100 * r.overall:.1f} %; "
                 f"worst stage {worst}: {100 * r.per_stage[worst]:.1f} %; stage {N - 1}: "
                 f"{100 * r.per_stage[-1]:.1f} %; rho max at stage 6 / {N - 1}: "
                 f"{r.rho_max[min(6, N - 1)]:.3f} / {r.rho_max[-1]:.3f}; "
                 f"RMSE nominal {r.rmse_nominal_m:.4f} m")
    return "\n".join(lines)


ROLLOUT_ESTIMATOR = ("held", "running")


def measure_coverage_estimated(scenario, kind: str, at_s: float, samples: int,
                               seed: int = 0, rollout_estimator: str = "held",
                               **overrides) -> CoverageResult:
    """`measure_coverage` with the parameter estimator on (issue 13): the tubes of the plan
    at k0 are sized by the estimator's W(k0) (shrunk from the prior box by the flight so
    far, nominal parameters), so the samples are the deviations dp from the estimate that
    W claims: dp uniform in {dp' W(k0)^-1 dp <= 1} (a third on its boundary), and the
    plant switches at (k0 - 1/2) period to p_hat(k0) + dp. The reference is the flight
    whose plant switches to p_hat(k0) itself.

    `rollout_estimator`: ``held`` (default), every flight's estimator stops taking samples
    after the preparation the tubes of the plan at k0 came from
    (`Controller.hold_estimate`), so over the horizon each flight is flown by the model
    and W that plan was made with. That is what the tubes are a promise about: the
    deviations of the inputs under the feedback of the plan's model for p in its W
    (Sect. II-A; a later estimate makes a new plan with its own tubes, not a deviation
    the old ones describe). ``running``: the estimators keep learning over the horizon,
    the adaptive closed loop, whose inputs also move with p_hat (the learned part of dp),
    which the fixed-model tubes do not contain (docs/results/wave3/s14-pair)."""
    from flightctl import make_controller
    from sitl.closed_loop import fly

    if rollout_estimator not in ROLLOUT_ESTIMATOR:
        raise ValueError(f"rollout_estimator: {rollout_estimator!r} (allowed: "
                         f"{', '.join(ROLLOUT_ESTIMATOR)})")
    overrides = {**overrides, "estimation.enabled": True}
    probe = make_controller(kind, scenario, **overrides)
    scenario = probe.scenario
    N, period = probe.N, probe.period_s
    k0 = int(round(at_s / period))
    if k0 < 1 or (k0 + N) * period > scenario.duration_s + 1e-9:
        raise ValueError(f"--at: {at_s} s leaves no full horizon inside the flight")
    short = dataclasses.replace(scenario, duration_s=(k0 + N + 1) * period)
    dp_at_s = (k0 - 0.5) * period
    history = fly(short, probe, log_tubes=True).estimation["series"]
    # the tubes of the plan at k0 (as in `measure_coverage`): time-aligned, those of the
    # preparation after k0 - 1, sized by that preparation's estimate
    k_tube = k0 - 1 if kind != "zoro" and scenario.controller.tube_alignment == "time" else k0
    p_hat = np.array(history["p_hat"][k_tube])
    W = np.array(history["param_weight"][k_tube])
    lam, V = np.linalg.eigh(0.5 * (W + W.T))
    factor = V * np.sqrt(np.maximum(lam, 0.0))                     # L L' = W
    dps = parameter_samples(np.ones(len(p_hat)), samples, seed) @ factor.T
    shift = p_hat - np.array(scenario.vehicle.nominal_params)

    def flown(dp, log_tubes=False):
        held = []

        def hold_after_k_tube(t, x, u, controller):
            # after cycle k_tube's preparation, the one the plan at k0 and its tubes came from
            if rollout_estimator == "held" and int(round(t / period)) == k_tube:
                controller.hold_estimate()
                held.append(controller.estimator.p_hat.copy())

        controller = make_controller(kind, scenario)
        run = fly(short, controller, dp=dp, dp_at_s=dp_at_s, log_tubes=log_tubes,
                  on_cycle=hold_after_k_tube)
        if held and (not np.array_equal(controller.estimator.p_hat, held[0])
                     or np.abs(held[0] - p_hat).max() > HISTORY_ATOL):
            raise RuntimeError("a held estimate moved, or was not the plan's at k0")
        return run

    nominal = flown(shift, log_tubes=True)
    if len(nominal.u) < k0 + N:
        raise RuntimeError(f"the nominal flight ended at {nominal.t[-1]:.2f} s "
                           f"({nominal.failure_reason}), before {at_s} s + the horizon")
    rho, u_nom = nominal.rho_u[k_tube], nominal.u[k0:k0 + N]
    deviation = []
    for dp in dps:
        run = flown(shift + dp)
        if len(run.u) < k0 + N:
            continue
        if np.abs(run.u[:k0 + 1] - nominal.u[:k0 + 1]).max() > HISTORY_ATOL:
            raise RuntimeError("the flights do not share their history up to k0")
        deviation.append(np.abs(run.u[k0:k0 + N] - u_nom))
    dev = np.array(deviation)
    inside = dev <= rho[None] + 1e-12
    half = N // 2
    return CoverageResult(
        scenario=scenario.name, controller=f"{kind}+estimate ({rollout_estimator})",
        tube_gains=scenario.controller.tube_gains, at_s=k0 * period, k0=k0,
        samples=len(dev), failed=samples - len(dev),
        per_stage=inside.mean(axis=(0, 2)), rho_max=rho.max(axis=1),
        deviation_max=dev.max(axis=(0, 2)), overall=float(inside[:, 1:].mean()),
        head=float(inside[:, 1:half + 1].mean()), tail=float(inside[:, half + 1:].mean()),
        rmse_nominal_m=float("nan"), remark3=scenario.controller.remark3)
