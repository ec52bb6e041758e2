"""Issue 14 tables from what `run_tube_gains*.sh` stored: coverage per tube_gains value,
Table V (track-B) and Table VI (aperture) per value next to today's rows.

    python docs/results/tube_gains_tables.py > docs/results/tube_gains.md

The new campaigns fly ST-MPC only (standard MPC has no tubes, so tube_gains does not
change it): P_nie,nbs and t_p are computed against the standard-MPC runs of today's
campaign of the same setting, point by point on the same grid indices.
"""

import json
import math
from pathlib import Path

from flightctl.campaign.metrics import aperture_metrics, tracking_metrics
from flightctl.campaign.store import CampaignStore

ROOT = Path(__file__).resolve().parent
SETTINGS = ("paper", "infinite-tail", "receding")
NAMES = {"st-mpc": "ST-MPC", "st-mpc-lqr": "ST-MPC-LQR", "zoro": "zoRO", "mpc": "MPC"}


def f(v, digits=1):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def coverage_rows():
    out = []
    for path in sorted((ROOT / "coverage").glob("*.json")):
        for r in json.loads(path.read_text())["coverage"]:
            N = len(r["per_stage"])
            worst = min(range(1, N), key=lambda i: r["per_stage"][i])
            out.append((r["scenario"], r["at_s"], r["controller"], r["tube_gains"], [
                f"{r['scenario']}", f"{r['at_s']:.1f}", NAMES[r["controller"]],
                r["tube_gains"] if r["controller"] != "zoro" else "(fixed K)",
                str(r["samples"]) + (f" ({r['failed']} failed)" if r["failed"] else ""),
                f(100 * r["head"]), f(100 * r["tail"]), f"**{f(100 * r['overall'])}**",
                f"{f(100 * r['per_stage'][worst])} (stage {worst})",
                f(100 * r["per_stage"][-1]),
                f"{r['rho_max'][6]:.3f} / {r['rho_max'][-1]:.3f}",
                f(r["rmse_nominal_m"], 4)]))
    order = {s: i for i, s in enumerate(SETTINGS)}
    out.sort(key=lambda t: (t[0], t[1], t[2], order.get(t[3], 9)))
    head = ["scenario", "t [s]", "controller", "tube_gains", "samples", "stages 1-12 [%]",
            "13-24 [%]", "whole horizon 1-24 [%]", "worst stage [%]", "stage 24 [%]",
            "rho max stage 6 / 24", "RMSE nominal [m]"]
    return head, [t[4] for t in out]


def table(head, body):
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def runs(folder):
    store = CampaignStore(ROOT / folder)
    return list(store.rows()) if store.runs_path.exists() else []


def tracking(case="track-B"):
    today = runs(case)
    body = []
    met = tracking_metrics(today)
    for kind in ("mpc", "st-mpc", "zoro"):
        body.append(_tracking_row(case, kind, "paper" if kind == "st-mpc" else "-", met[kind],
                                  case))
    for tg in SETTINGS[1:]:
        new = runs(f"{case}-{tg}")
        if new:
            m = tracking_metrics(new, ["st-mpc"])["st-mpc"]
            body.append(_tracking_row(case, "st-mpc", tg, m, f"{case}-{tg}"))
    head = ["Case", "Method", "tube_gains", "RMSE deviation [m] mean (± std)",
            "Maximum deviation [m]", "Nominal RMSE [m]", "Cumul. state cost",
            "Cumul. input cost", "Failed runs", "folder"]
    return table(head, body)


def _tracking_row(case, kind, tg, m, folder):
    return [case, NAMES[kind], tg,
            f"{m['rmse_deviation_mean']:.3f} (±{m['rmse_deviation_std']:.3f})",
            f"{m['max_deviation']:.3f}", f"{m['nominal_rmse']:.3f}",
            f"{m['state_cost_mean']:.0f} (±{m['state_cost_std']:.0f})",
            f"{m['input_cost_mean']:.0f} (±{m['input_cost_std']:.0f})",
            f"{m['failures']}/{m['runs']}" + (" (partial)" if m["runs"] < 450 else ""),
            f"`{folder}`"]


def aperture():
    body = []
    for N in (25, 35):
        for qv in ("0.02", "0.05"):
            base = f"aperture-N{N}-Qv{qv}"
            today = runs(base)
            if not today:
                continue
            met = aperture_metrics(today)
            for kind in ("mpc", "st-mpc", "st-mpc-lqr", "zoro"):
                body.append(_aperture_row(N, qv, kind, "paper" if kind.startswith("st")
                                          else "-", met[kind], base))
            mpc_rows = [r for r in today if r["controller"] == "mpc"]
            for tg in SETTINGS[1:]:
                new = runs(f"{base}-{tg}")
                if not new:
                    continue
                m = aperture_metrics(new + mpc_rows, ["st-mpc"])["st-mpc"]
                body.append(_aperture_row(N, qv, "st-mpc", tg, m, f"{base}-{tg}"))
    head = ["Method", "N", "Q_v", "tube_gains", "Success P_ie [%]",
            "P_nie (P_nie,nbs) [%]", "total [%]", "t_p [s] mean (± std)", "failures",
            "folder"]
    return table(head, body)


def _aperture_row(N, qv, kind, tg, m, folder):
    fails = ", ".join(f"{k} {v}" for k, v in sorted(m["failures"].items())) or "-"
    runs_note = "" if m["runs"] >= 450 else f" ({m['runs']} runs, partial)"
    return [NAMES[kind], str(N), qv, tg, f(m["success_ie"]),
            f"{f(m['success_nie'])} ({f(m['success_nie_nbs'])})",
            f(m["success_total"]) + runs_note,
            f"{m['tp_mean']:.3f} (±{m['tp_std']:.3f})", fails, f"`{folder}`"]


def main():
    print("<!-- generated by docs/results/tube_gains_tables.py -->")
    print("## Coverage of the input tubes per tube_gains (`flightctl coverage`)\n")
    print(table(*coverage_rows()))
    print("\n## Table V, track-B, per tube_gains\n")
    print(tracking())
    print("\n## Table VI, aperture, per tube_gains\n")
    print(aperture())


if __name__ == "__main__":
    main()
