"""One campaign run as a self-contained task: what a pool process or a Dask worker executes.

A task carries everything it needs (the resolved scenario with the campaign's controller
settings, the controller kind, dp and, for grid runs, the nominal positions r_nom), so a
worker needs no shared file system. The compiled model and the plant function are cached
per process (functools.lru_cache in flightctl.rti and sitl.plant): a long-lived worker
compiles/loads them once, at its first task, and only builds a light Controller per run.

Metrics are computed here with math.fsum: numpy's pairwise sums depend on the memory
alignment of the array, which made FlightResult.rmse_to_reference_m differ in the last bit
between identical flights in one process. The trajectories themselves are bitwise equal.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import math  # noqa: E402
import socket  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402

# A Dask worker may run several tasks in threads of one process; the compiled functions'
# work buffers and the GIL make that no faster and possibly unsafe, so flights in one
# process run one at a time (start workers with --nthreads 1 to use the cores).
_FLIGHT_LOCK = threading.Lock()


EXAMPLE_INDEX = -2   # RunSpec.index of the example run (Fig. 5); -1 is the nominal run


@dataclass(frozen=True)
class RunSpec:
    controller: str          # kind: mpc, st-mpc, st-mpc-lqr, zoro
    run: str                 # "nominal", "g0000".., "example"
    index: int               # grid index, -1 nominal, -2 example
    dp: tuple[float, float, float, float]
    inside: bool


def _fsum_rows_sq(a: np.ndarray) -> np.ndarray:
    """Per row sqrt(sum of squares), in a fixed order."""
    return np.array([math.sqrt(math.fsum(v * v for v in row)) for row in a.tolist()])


def deviation(r: np.ndarray, r_nom: np.ndarray) -> np.ndarray:
    """||r(k) - r_nom(k)|| sample by sample over the common length (footnote 7)."""
    n = min(len(r), len(r_nom))
    return _fsum_rows_sq(np.asarray(r[:n]) - np.asarray(r_nom[:n]))


def rmse(norms: np.ndarray) -> float:
    """sqrt(mean(norms^2)), exactly rounded sums."""
    if len(norms) == 0:
        return math.nan
    return math.sqrt(math.fsum(v * v for v in np.asarray(norms).tolist()) / len(norms))


def flight_costs(scenario, x: np.ndarray, u: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """Cumulative state and input cost of (35)/(36) with unit weight per sample, as
    TrackingCost.value but summed with math.fsum."""
    from flightctl.ocp import TrackingCost

    cost = TrackingCost(scenario)
    e = cost.state_residual(x, scenario.reference(t))
    state = math.fsum((cost.state_weight * e**2).ravel().tolist())
    inputs = math.fsum((cost.input_weight * (u - cost.u_ref) ** 2).ravel().tolist())
    return state, inputs


def estimation_columns(record: dict | None) -> dict:
    """The runs.csv fields of a flight's `estimation` record (nan without an estimator)."""
    out = {}
    names = ("gx", "gy", "gz", "mp")
    for column, key in (("p_hat", "p_hat"), ("p_std", "p_std"), ("p_error", "p_error"),
                        ("w_half", "param_halfwidth")):
        values = record[key] if record is not None else [math.nan] * 4
        out.update({f"{column}_{n}": float(v) for n, v in zip(names, values, strict=True)})
    t_conv = None if record is None else record["convergence"]["t_converged_s"]
    out["t_converged_s"] = math.nan if t_conv is None else t_conv
    out["estimator_jumps"] = math.nan if record is None else float(record["jumps"])
    return out


def run_flight(scenario, spec: RunSpec, r_nom: np.ndarray | None = None) -> dict:
    """Fly one run; return {"row": CSV fields, "series": {t, r, u, e}}; the nominal run's
    series adds rd (reference), the example run's rho_stage1 (K, 4)."""
    import flightctl  # noqa: F401  (BLAS thread setting, before numpy work)
    from flightctl.controllers import make_controller
    from sitl.closed_loop import fly

    with _FLIGHT_LOCK:
        start, cpu_start = time.perf_counter(), time.process_time()
        # make_controller, not Controller: it attaches the estimator `estimation` asks for
        controller = make_controller(spec.controller, scenario)
        res = fly(scenario, controller, dp=np.array(spec.dp, dtype=float),
                  log_tubes=spec.index == EXAMPLE_INDEX)
        wall = time.perf_counter() - start
        cpu = time.process_time() - cpu_start
    ref = scenario.reference(res.t)[0]
    rmse_ref = rmse(_fsum_rows_sq(res.r - ref))
    state_cost, input_cost = flight_costs(scenario, res.x, res.u, res.t)
    if r_nom is None:
        e = np.zeros(len(res.t))
    else:
        e = deviation(res.r, r_nom)
    row = {
        "controller": spec.controller, "run": spec.run, "index": spec.index,
        "gx": spec.dp[0], "gy": spec.dp[1], "gz": spec.dp[2], "mp": spec.dp[3],
        "inside": spec.inside, "success": res.success,
        "failure_reason": res.failure_reason or "",
        "t_pass": res.t_pass if res.t_pass is not None else math.nan,
        "samples": len(res.t),
        "rmse_to_reference_m": rmse_ref,
        "rmse_deviation_m": rmse(e) if len(e) else math.nan,
        "max_deviation_m": float(max(e.tolist())) if len(e) else math.nan,
        "state_cost": state_cost, "input_cost": input_cost,
        "saturated_fraction": res.saturated_fraction,
        "solver_failures": res.solver_failures, "capped_radii": res.capped_radii,
        "wall_s": wall, "worker": f"{socket.gethostname()}:{os.getpid()}",
        "min_height_m": res.envelope["min_height_m"],
        "max_tilt_deg": res.envelope["max_tilt_deg"],
        "max_speed_m_s": res.envelope["max_speed_m_s"],
        "envelope_violations": ";".join(f"{k}:{n}" for k, n in
                                        res.envelope["envelope_violations"].items() if n),
        "max_slack": res.max_slack,
        **estimation_columns(res.estimation),
    }
    series = {"t": res.t, "r": res.r, "u": res.u, "e": e}
    if spec.index == -1:
        series["rd"] = ref
    if res.rho_u is not None and res.rho_u.shape[1] > 1:
        # Fig. 5's tightened bounds: stage 1 of each plan (stage 0 always has rho = 0)
        series["rho_stage1"] = res.rho_u[:, 1, :]
    return {"row": row, "series": series, "cpu_s": cpu}
