"""A few track-A grid points with and without estimation (not a campaign).

For MPC and ST-MPC, each without and with `estimation.enabled`: the nominal flight (p = p_c,
r_nom of footnote 7, per variant) and the perturbed flights; the RMSE and maximum deviation
from r_nom (whole flight and after 3 s), the convergence time of the estimate (|m_p error|
<= 0.02 kg and |gx|, |gy| errors <= 5 mm from then on), and a payload change at 4 s
(dp_at): its re-convergence time and the deviation transient after it. Writes
track_a_points.md/.json and track_a_estimate.png.

Run:  nice -n 19 python docs/results/estimation/track_a_points.py
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

from flightctl import make_controller  # noqa: E402
from flightctl.campaign.tasks import deviation, rmse  # noqa: E402
from flightctl.scenario import load_scenario  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

SCENARIO = load_scenario("track-A")
DT = SCENARIO.controller.dt_s
POINTS = [(0.04, -0.04, 0.02, 0.1), (-0.04, 0.04, -0.02, -0.1), (0.04, 0.04, 0.0, -0.06),
          (-0.02, -0.04, 0.02, 0.06), (0.02, -0.02, 0.0, 0.05)]
CHANGE = (0.02, -0.02, 0.0, 0.1)     # a payload picked up at 4 s, slightly off centre
CHANGE_AT_S = 4.0
CONTROLLERS = ("mpc", "st-mpc")


def converged_at(series, start_s=0.0):
    """Flight time from which |m_p err| <= 0.02 kg and |gx|, |gy| err <= 5 mm hold."""
    t = np.array(series["t"])
    e = np.abs(np.array(series["p_error"]))
    ok = (e[:, 3] <= 0.02) & (e[:, 0] <= 0.005) & (e[:, 1] <= 0.005)
    after = t >= start_s
    bad = np.where(after & ~ok)[0]
    if len(bad) == 0:
        return float(t[after][0]) - start_s
    return None if bad[-1] + 1 >= len(t) else float(t[bad[-1] + 1]) - start_s


def flight(kind, estimate, dp, dp_at_s=0.0):
    ctrl = make_controller(kind, SCENARIO, **{"estimation.enabled": estimate})
    return fly(SCENARIO, ctrl, dp=np.array(dp, dtype=float), dp_at_s=dp_at_s)


def main():
    out = {"load_start": os.getloadavg(), "points": POINTS, "change": CHANGE, "rows": []}
    examples = {}
    for kind in CONTROLLERS:
        for estimate in (False, True):
            nominal = flight(kind, estimate, (0, 0, 0, 0))
            r_nom = nominal.r
            for label, dp, at in [*[(f"g{i}", p, 0.0) for i, p in enumerate(POINTS)],
                                  ("change@4s", CHANGE, CHANGE_AT_S)]:
                res = flight(kind, estimate, dp, at)
                e = deviation(res.r, r_nom)
                t = res.t[:len(e)]
                late = t >= 3.0
                row = {"controller": kind, "estimation": estimate, "run": label,
                       "dp": list(dp), "success": res.success,
                       "rmse_deviation_m": rmse(e), "rmse_deviation_after_3s_m": rmse(e[late]),
                       "max_deviation_m": float(e.max())}
                if at > 0:
                    after = t >= at
                    row["max_deviation_after_change_m"] = float(e[after].max())
                    row["rmse_deviation_after_change_m"] = rmse(e[after])
                if estimate:
                    s = res.estimation["series"]
                    row["convergence_s"] = converged_at(s)
                    if at > 0:
                        row["reconvergence_s"] = converged_at(s, at)
                        row["detected_changes"] = res.estimation["jumps"]
                    row["final_error"] = res.estimation["p_error"]
                    if label in ("g0", "change@4s") and kind == "st-mpc":
                        examples[label] = (res, e)
                out["rows"].append(row)
                print(json.dumps(row), flush=True)
    out["load_end"] = os.getloadavg()
    (HERE / "track_a_points.json").write_text(json.dumps(out, indent=1))
    write_table(out)
    plot(examples)


def fmt(v, digits=4):
    return "never" if v is None else f"{v:.{digits}f}"


def write_table(out):
    lines = ["# Track-A grid points with and without estimation "
             "(docs/results/estimation/track_a_points.py)", "",
             f"Load (1, 5, 15 min) at start {out['load_start']}, at end {out['load_end']}.",
             "Deviation from each variant's own nominal flight (p = p_c). Convergence: "
             "|m_p err| <= 0.02 kg and |gx|, |gy| err <= 5 mm from then on.", "",
             "| controller | estimation | run | dp | RMSE dev. m | after 3 s | max dev. m | "
             "convergence s | final error (gx, gy, gz m; m_p kg) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in out["rows"]:
        if r["run"].startswith("change"):
            continue
        fe = " ".join(f"{v:+.1e}" for v in r.get("final_error", [])) or "-"
        lines.append(f"| {r['controller']} | {'on' if r['estimation'] else 'off'} | {r['run']} "
                     f"| {r['dp']} | {fmt(r['rmse_deviation_m'])} | "
                     f"{fmt(r['rmse_deviation_after_3s_m'])} | {fmt(r['max_deviation_m'])} | "
                     f"{fmt(r.get('convergence_s'), 2) if r['estimation'] else '-'} | {fe} |")
    lines += ["", f"Payload change dp = {list(CHANGE)} at {CHANGE_AT_S} s:", "",
              "| controller | estimation | max dev. after the change m | RMSE dev. after m | "
              "detected | re-convergence s |", "|---|---|---|---|---|---|"]
    for r in out["rows"]:
        if not r["run"].startswith("change"):
            continue
        lines.append(f"| {r['controller']} | {'on' if r['estimation'] else 'off'} | "
                     f"{fmt(r['max_deviation_after_change_m'])} | "
                     f"{fmt(r['rmse_deviation_after_change_m'])} | "
                     f"{r.get('detected_changes', '-')} | "
                     f"{fmt(r.get('reconvergence_s'), 2) if r['estimation'] else '-'} |")
    (HERE / "track_a_points.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def plot(examples):
    import matplotlib  # deferred: optional, heavy

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex="col")
    names = ("gx m", "gy m", "gz m", "m_p kg")
    for col, label in enumerate(("g0", "change@4s")):
        if label not in examples:
            continue
        res, e = examples[label]
        s = res.estimation["series"]
        t, p, sd = np.array(s["t"]), np.array(s["p_hat"]), np.array(s["p_std"])
        true = p - np.array(s["p_error"])
        for i, ax_i in ((0, 0), (1, 0), (3, 1)):
            ax = axes[ax_i, col]
            ax.plot(t, p[:, i], label=f"{names[i]} estimate")
            ax.fill_between(t, p[:, i] - 2 * sd[:, i], p[:, i] + 2 * sd[:, i], alpha=0.3)
            ax.plot(t, true[:, i], "k--", lw=1, label=f"{names[i]} true")
            ax.legend(fontsize=7, loc="right")
        W = np.array(s["param_weight"])
        W0 = np.diag(np.square(SCENARIO.controller.param_deviation_max))
        ratio = np.sqrt(np.einsum("kii->ki", W) / np.diag(W0))
        ax = axes[2, col]
        for i in range(4):
            ax.semilogy(t, ratio[:, i], label=f"sqrt(W_ii / W0_ii) {names[i]}")
        ax.plot(res.t[:len(e)], e / max(e.max(), 1e-9), "k", lw=0.8,
                label="|r - r_nom| / max")
        ax.set_xlabel("flight time s")
        ax.legend(fontsize=7)
        axes[0, col].set_title(f"ST-MPC with estimation, track-A, dp = "
                               f"{res.dp} from t = {res.dp_at_s} s", fontsize=9)
    fig.tight_layout()
    fig.savefig(HERE / "track_a_estimate.png", dpi=110)


if __name__ == "__main__":
    main()
