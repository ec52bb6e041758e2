"""One in-process closed-loop flight: a controller against the plant, no network, no clock.

This is what `flightctl sim` runs and what campaigns repeat; its metrics are those of
Tables V and VI.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightctl.controllers import Controller
from flightctl.envelope import TERMINAL, envelope_metrics, first_violation
from flightctl.model import hover_state
from flightctl.ocp import TrackingCost
from flightctl.scenario import Scenario
from sitl.plant import Plant


@dataclass
class FlightResult:
    scenario: str
    controller: str
    dp: list
    dp_at_s: float
    success: bool
    failure_reason: str | None
    t_pass: float | None
    rmse_to_reference_m: float
    state_cost: float
    input_cost: float
    saturated_fraction: float
    solver_failures: int
    capped_radii: int
    timing_ms: dict
    t: np.ndarray           # (K,) s
    r: np.ndarray           # (K, 3) m, world ENU
    u: np.ndarray           # (K, 4) model units, commanded
    x: np.ndarray           # (K, 13)
    envelope: dict = field(default_factory=dict)  # envelope_metrics of the true states
    max_slack: float = 0.0             # largest slack of the soft path rows in the flight
    slack: np.ndarray | None = None    # (K, R) per cycle, the limits' worst violations in
    slack_labels: tuple = ()           # the plan (prediction.slack); labels (R,)
    rho_u: np.ndarray | None = None    # (K, N, 4) with log_tubes
    u_pred: np.ndarray | None = None   # (K, N, 4) with log_tubes
    extra: dict = field(default_factory=dict)
    estimation: dict | None = None     # with an estimator: `estimation_record`

    def summary(self) -> dict:
        """The JSON record of `flightctl sim --json` (time series as lists)."""
        out = {k: getattr(self, k) for k in (
            "scenario", "controller", "dp", "dp_at_s", "success", "failure_reason", "t_pass",
            "rmse_to_reference_m", "state_cost", "input_cost", "saturated_fraction",
            "solver_failures", "capped_radii", "timing_ms", "max_slack")}
        out.update(self.envelope)
        if self.slack is not None:
            out["slack"] = self.slack.tolist()
            out["slack_labels"] = list(self.slack_labels)
        for k in ("t", "r", "u"):
            out[k] = getattr(self, k).tolist()
        if self.rho_u is not None:
            out["rho_u"] = self.rho_u.tolist()
            out["u_pred"] = self.u_pred.tolist()
        if self.estimation is not None:
            out["estimation"] = self.estimation
        return out


CONVERGENCE_TOL = np.array([0.005, 0.005, np.inf, 0.02])
"""|error| bounds of (gx, gy, gz, m_p) in m, m, m, kg that count as converged (issue 13's
targets; gz is not held to one: it is identifiable only while the attitude changes)."""


def convergence_times(t, error, p_true, tol=CONVERGENCE_TOL) -> dict:
    """When the estimate entered the `tol` box and stayed there, judged on the plant's
    true p: `t_converged_s` over the flight up to a change of the true p (a payload
    change, `--dp-at`) or the whole flight, `t_reconverged_s` the time from the change
    (None without one); None where the error never settled in its segment."""
    t, inside = np.asarray(t), np.all(np.abs(np.asarray(error)) <= tol, axis=1)
    p_true = np.asarray(p_true)
    changed = np.flatnonzero(np.any(p_true != p_true[0], axis=1))
    split = changed[0] if len(changed) else len(t)

    def settled(lo, hi):
        if hi <= lo or not inside[hi - 1]:
            return None
        out = np.flatnonzero(~inside[lo:hi])
        first = lo if len(out) == 0 else lo + out[-1] + 1
        return float(t[first] - t[lo])

    return {"tolerance": [None if not np.isfinite(v) else float(v) for v in tol],
            "t_converged_s": settled(0, split),
            "t_reconverged_s": settled(split, len(t)) if split < len(t) else None}


def param_halfwidth(weights) -> np.ndarray:
    """(K, 4) half-widths sqrt(W_ii) of the tube ellipsoid along each parameter (m, m, m,
    kg): the box that just contains the ellipsoid p' W^-1 p <= 1."""
    return np.sqrt(np.maximum(np.diagonal(np.asarray(weights), axis1=1, axis2=2), 0.0))


def estimation_record(t, p_hat, p_std, p_true, weights, jumps: int) -> dict:
    """The estimate against the plant's true p: final values, convergence times and series
    (K samples).

    p_hat, p_std, p_true (K, 4) = (gx, gy, gz, m_p) in m, m, m, kg; weights (K, 4, 4) the
    tube W used, also as its half-widths sqrt(W_ii) per cycle; error = p_hat - p_true."""
    p_hat, p_true = np.asarray(p_hat), np.asarray(p_true)
    error = p_hat - p_true
    half = param_halfwidth(weights)
    return {"p_hat": p_hat[-1].tolist(), "p_std": np.asarray(p_std)[-1].tolist(),
            "p_true": p_true[-1].tolist(), "p_error": error[-1].tolist(), "jumps": jumps,
            "param_halfwidth": half[-1].tolist(),
            "convergence": convergence_times(t, error, p_true),
            "series": {"t": np.asarray(t).tolist(), "p_hat": p_hat.tolist(),
                       "p_std": np.asarray(p_std).tolist(), "p_error": error.tolist(),
                       "param_halfwidth": half.tolist(),
                       "param_weight": np.asarray(weights).tolist()}}


def _stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def passed_aperture(scenario: Scenario, r: np.ndarray) -> np.ndarray:
    """Per sample, whether the drone has fully passed the aperture's far edge (along x,
    in the direction from the start to the goal)."""
    ap = scenario.aperture
    if scenario.goal[0] >= scenario.start[0]:
        return r[:, 0] > ap.x_range[1]
    return r[:, 0] < ap.x_range[0]


def fly(scenario: Scenario, controller: Controller, dp=None, dp_at_s: float = 0.0,
        log_tubes: bool = False, on_cycle=None, measure=None) -> FlightResult:
    """Fly `scenario` for its duration; stop early on a plant event or solver failure.

    The run fails when the plant's true state leaves the envelope (flightctl.envelope:
    ground contact or a keep-out box end the flight; tilt, speed, ceiling and geofence are
    counted and the flight goes on; `failure_reason` names the first), on an aperture
    violation or divergence; with `strict`, on a QP failure in the aperture scenario
    (footnote 8: the MPC became infeasible); elsewhere
    after N - 1 consecutive QP failures (the shifted fallback is used up); and in the
    aperture scenario if the drone never passes the aperture.

    `measure(x)` -> the state estimate the controller gets for the true state x (default:
    x itself; e.g. the SITL's odometry noise); the record and the judgement use the truth.
    """
    period = controller.period_s
    dp = np.zeros(4) if dp is None else np.asarray(dp, dtype=float)
    x0 = hover_state(scenario.start)
    plant = Plant(scenario.vehicle, period, x0, dp, dp_at_s, aperture=scenario.aperture,
                  floor_z_m=scenario.envelope.floor_z_m)
    steps = int(round(scenario.duration_s / period))
    ts, xs, us, rhos, upreds, slacks = [], [], [], [], [], []
    est = controller.estimator
    p_hats, p_stds, p_trues, weights = [], [], [], []
    fb_ms, prep_ms = [], []
    failure = None
    x = x0
    controller.initialize(x0, 0.0)
    for k in range(steps):
        t = k * period
        u = controller.feedback(x if measure is None else measure(x), t)
        status = controller.last_status
        controller.prepare()
        fb_ms.append(controller.times.feedback)
        prep_ms.append(controller.times.preparation)
        ts.append(t)
        xs.append(x)
        us.append(u)
        pred = controller.prediction
        slacks.append(pred.slack if pred.slack is not None else np.zeros(len(pred.row_labels)))
        if est is not None:  # the estimate the next QP uses, from samples up to time t
            p_hats.append(est.p_hat.copy())
            p_stds.append(est.std)
            p_trues.append(plant.params(max(t - period, 0.0)))
            weights.append(controller.prediction.param_weight)
        if log_tubes:
            rhos.append(controller.prediction.rho_u)
            upreds.append(controller.prediction.u)
        if on_cycle is not None:
            on_cycle(t, x, u, controller)
        # strict (the paper, footnote 8): a failed QP in the aperture scene is a failure;
        # otherwise the plant judges, and only a used-up fallback ends the flight
        strict_aperture = scenario.kind == "aperture" and controller.rti.strict
        if not status.ok and (strict_aperture or controller.diagnostics
                              .consecutive_failures >= controller.N - 1):
            failure = f"solver_failed:{status.value}"
            break
        step = plant.step(u)
        x = step.x
        if step.event is not None:
            failure = failure or step.event.value
            break
        broken = first_violation(scenario.envelope, x)
        if broken is not None and failure is None:
            failure = f"envelope_{broken.value}"
        if broken in TERMINAL:
            break
    t_arr, x_arr, u_arr = np.array(ts), np.array(xs), np.array(us)
    # the judgement covers the state the flight ended in (a crash is its last sample)
    env = envelope_metrics(scenario.envelope, np.vstack([x_arr, x[None]]))
    r = x_arr[:, 0:3]
    ref = scenario.reference(t_arr)
    rmse = float(np.sqrt(np.mean(np.sum((r - ref[0]) ** 2, axis=1))))
    cost = TrackingCost(scenario)
    state_cost, input_cost = cost.value(x_arr, u_arr, ref)
    v = scenario.vehicle
    span = v.input_max - v.input_min
    saturated = np.mean((u_arr >= v.input_max - 1e-6 * span) | (u_arr <= v.input_min
                                                                 + 1e-6 * span))
    t_pass = None
    if scenario.kind == "aperture":
        passed = passed_aperture(scenario, r)
        t_pass = float(t_arr[np.argmax(passed)]) if passed.any() else None
        if failure is None and t_pass is None:
            failure = "did_not_pass"
    return FlightResult(
        scenario=scenario.name, controller=controller.kind, dp=dp.tolist(), dp_at_s=dp_at_s,
        success=failure is None, failure_reason=failure, t_pass=t_pass,
        rmse_to_reference_m=rmse, state_cost=state_cost, input_cost=input_cost,
        saturated_fraction=float(saturated),
        solver_failures=controller.diagnostics.solver_failures,
        capped_radii=controller.diagnostics.capped_radii,
        timing_ms={"feedback": _stats(fb_ms), "preparation": _stats(prep_ms)},
        envelope=env, max_slack=controller.diagnostics.max_slack,
        slack=np.array(slacks), slack_labels=controller.prediction.row_labels,
        t=t_arr, r=r, u=u_arr, x=x_arr,
        rho_u=np.array(rhos) if log_tubes else None,
        u_pred=np.array(upreds) if log_tubes else None,
        estimation=None if est is None else estimation_record(ts, p_hats, p_stds, p_trues,
                                                              weights, est.jumps))
