"""The statistics of Tables V and VI from the run table (and Fig. 6 from the series).

All over the grid runs only (the nominal and the Fig. 5 example run are not grid points).
Means and standard deviations are population ones (ddof = 0), summed with math.fsum so
that the same runs give the same digits whatever order they finished in.
"""

from __future__ import annotations

import math

import numpy as np

BASELINE = "mpc"


def mean_std(values) -> tuple[float, float]:
    v = [float(x) for x in values]
    if not v:
        return math.nan, math.nan
    m = math.fsum(v) / len(v)
    return m, math.sqrt(math.fsum((x - m) ** 2 for x in v) / len(v))


def grid_rows(rows, controller: str | None = None) -> list[dict]:
    out = [r for r in rows if r["index"] >= 0
           and (controller is None or r["controller"] == controller)]
    return sorted(out, key=lambda r: (r["controller"], r["index"]))


def controllers_in(rows) -> list[str]:
    seen = []
    for r in rows:
        if r["controller"] not in seen:
            seen.append(r["controller"])
    return seen


def tracking_metrics(rows, controllers=None) -> dict[str, dict]:
    """Table V per controller: RMSE deviation from the own nominal (mean, std), maximum
    deviation, nominal RMSE to r_d, cumulative state and input cost (mean, std)."""
    out = {}
    for kind in controllers or controllers_in(rows):
        g = grid_rows(rows, kind)
        nominal = [r for r in rows if r["controller"] == kind and r["run"] == "nominal"]
        dev_m, dev_s = mean_std(r["rmse_deviation_m"] for r in g)
        sc_m, sc_s = mean_std(r["state_cost"] for r in g)
        ic_m, ic_s = mean_std(r["input_cost"] for r in g)
        out[kind] = {
            "runs": len(g), "failures": sum(not r["success"] for r in g),
            "rmse_deviation_mean": dev_m, "rmse_deviation_std": dev_s,
            "max_deviation": max((r["max_deviation_m"] for r in g), default=math.nan),
            "nominal_rmse": nominal[0]["rmse_to_reference_m"] if nominal else math.nan,
            "state_cost_mean": sc_m, "state_cost_std": sc_s,
            "input_cost_mean": ic_m, "input_cost_std": ic_s,
        }
    return out


def _rate(flags) -> tuple[float, int]:
    flags = list(flags)
    return (100.0 * sum(flags) / len(flags) if flags else math.nan), len(flags)


def aperture_metrics(rows, controllers=None, baseline: str = BASELINE) -> dict[str, dict]:
    """Table VI per controller: success rate [%] on P_ie, P_nie, P_nie,nbs (outside E_p and
    at least one of this controller and `baseline` fails) and in total; t_p mean and std
    over the grid runs that succeed for both this controller and the baseline."""
    base = {r["index"]: r for r in grid_rows(rows, baseline)}
    out = {}
    for kind in controllers or controllers_in(rows):
        g = grid_rows(rows, kind)
        ie, ie_n = _rate(r["success"] for r in g if r["inside"])
        nie, nie_n = _rate(r["success"] for r in g if not r["inside"])
        total, total_n = _rate(r["success"] for r in g)
        if base:
            nbs_rows = [r for r in g if not r["inside"] and r["index"] in base
                        and not (r["success"] and base[r["index"]]["success"])]
            both = [r for r in g if r["success"] and r["index"] in base
                    and base[r["index"]]["success"]]
        else:  # no baseline in this campaign: nbs undefined, t_p over own successes
            nbs_rows, both = None, [r for r in g if r["success"]]
        nbs, nbs_n = _rate(r["success"] for r in nbs_rows) if nbs_rows is not None \
            else (math.nan, 0)
        tp_m, tp_s = mean_std(r["t_pass"] for r in both)
        failures = {}
        for r in g:
            if not r["success"]:
                key = r["failure_reason"].split(":")[0]
                failures[key] = failures.get(key, 0) + 1
        out[kind] = {"runs": total_n, "success_ie": ie, "n_ie": ie_n,
                     "success_nie": nie, "n_nie": nie_n,
                     "success_nie_nbs": nbs, "n_nie_nbs": nbs_n,
                     "success_total": total, "tp_mean": tp_m, "tp_std": tp_s,
                     "n_tp": len(both), "baseline": baseline if base else None,
                     "failures": failures}
    return out


def deviation_over_time(series: list[np.ndarray], samples: int) -> tuple[np.ndarray, ...]:
    """Mean and std of ||e_r(k)|| over runs, per sample k < samples; a run that ended early
    (failure) counts only while it flew. Returns (mean, std, count) (samples,)."""
    stack = np.full((len(series), samples), np.nan)
    for i, e in enumerate(series):
        n = min(samples, len(e))
        stack[i, :n] = e[:n]
    count = np.sum(~np.isnan(stack), axis=0)
    mean = np.array([math.fsum(c[~np.isnan(c)]) / max(1, n)
                     for c, n in zip(stack.T, count, strict=True)])
    std = np.array([math.sqrt(math.fsum((c[~np.isnan(c)] - m) ** 2) / max(1, n))
                    for c, m, n in zip(stack.T, mean, count, strict=True)])
    return mean, std, count
