"""Issue 14 tables from what `run_tube_gains*.sh` stored: coverage per tube_gains value,
Table V (track-B) and Table VI (aperture) per value next to today's rows.

    python docs/results/tube_gains_tables.py > docs/results/tube_gains.md

The new campaigns fly ST-MPC only (standard MPC has no tubes, so tube_gains does not
change it): P_nie,nbs and t_p are computed against the standard-MPC runs of today's
campaign of the same setting, point by point on the same grid indices.
"""

import json
import math
import re
from pathlib import Path

from flightctl.campaign.metrics import aperture_metrics, tracking_metrics
from flightctl.campaign.store import CampaignStore

ROOT = Path(__file__).resolve().parent
SETTINGS = ("paper", "infinite-tail", "receding")
NAMES = {"st-mpc": "ST-MPC", "st-mpc-lqr": "ST-MPC-LQR", "zoro": "zoRO", "mpc": "MPC"}


def f(v, digits=1):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def coverage_records():
    """Every result of coverage/*.json, with its remark3 (older files do not record it:
    theirs is in the file name)."""
    for path in sorted((ROOT / "coverage").glob("*.json")):
        for r in json.loads(path.read_text())["coverage"]:
            yield r | {"remark3": r.get("remark3") or ("own-stage" if "own-stage" in path.name
                                                       else "all-stages")}


def coverage_rows():
    out = []
    for r in coverage_records():
        N = len(r["per_stage"])
        worst = min(range(1, N), key=lambda i: r["per_stage"][i])
        remark3 = r["remark3"]
        zoro = r["controller"] == "zoro"
        out.append((r["scenario"], r["at_s"], r["controller"], r["tube_gains"], remark3, [
            f"{r['scenario']}", f"{r['at_s']:.1f}", NAMES[r["controller"]],
            r["tube_gains"] if not zoro else "(fixed K)", remark3 if not zoro else "-",
            str(r["samples"]) + (f" ({r['failed']} failed)" if r["failed"] else ""),
            f(100 * r["head"]), f(100 * r["tail"]), f"**{f(100 * r['overall'])}**",
            f"{f(100 * r['per_stage'][worst])} (stage {worst})",
            f(100 * r["per_stage"][-1]),
            f"{r['rho_max'][6]:.3f} / {r['rho_max'][-1]:.3f}",
            f(r["rmse_nominal_m"], 4)]))
    order = {s: i for i, s in enumerate(SETTINGS)}
    out.sort(key=lambda t: (t[0], t[1], t[2], order.get(t[3], 9), t[4]))
    head = ["scenario", "t [s]", "controller", "tube_gains", "remark3", "samples",
            "stages 1-12 [%]",
            "13-24 [%]", "whole horizon 1-24 [%]", "worst stage [%]", "stage 24 [%]",
            "rho max stage 6 / 24", "RMSE nominal [m]"]
    return head, [t[5] for t in out]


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
        if not new:
            continue
        m = tracking_metrics(new, ["st-mpc"])["st-mpc"]
        body.append(_tracking_row(case, "st-mpc", tg, m, f"{case}-{tg}"))
        if m["runs"] < 450:   # a partial campaign: today's ST-MPC on the same grid points
            done = {r["index"] for r in new}
            same = [r for r in today if r["controller"] == "st-mpc"
                    and (r["index"] in done or r["run"] == "nominal")]
            body.append(_tracking_row(case, "st-mpc", "paper, same points", tracking_metrics(
                same, ["st-mpc"])["st-mpc"], case))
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


def zoro_rows():
    """zoRO's tail against ST-MPC's paper and infinite-tail gains at the same cycles."""
    results = {}
    for path in sorted((ROOT / "coverage").glob("*.json")):
        if "own-stage" in path.name:
            continue
        for r in json.loads(path.read_text())["coverage"]:
            key = r["tube_gains"] if r["controller"] == "st-mpc" else r["controller"]
            results[(r["scenario"], round(r["at_s"], 3), key)] = r
    body = []
    for (scenario, at_s, key), z in sorted(results.items()):
        if key != "zoro":
            continue
        row = [scenario, f"{at_s:.1f}", str(z["samples"])]
        for r in (z, results.get((scenario, at_s, "paper")),
                  results.get((scenario, at_s, "infinite-tail"))):
            row += ([f(100 * r["tail"]), f(100 * r["per_stage"][-1]), f(100 * r["overall"])]
                    if r else ["-"] * 3)
        row.append(f"{z['rho_max'][6]:.3f} / {z['rho_max'][-1]:.3f}")
        body.append(row)
    head = ["scenario", "t [s]", "zoRO samples"]
    for who in ("zoRO (fixed K)", "ST-MPC paper", "ST-MPC infinite-tail"):
        head += [f"{who} stages 13-24 [%]", "stage 24 [%]", "whole [%]"]
    head.append("zoRO rho max stage 6 / 24")
    return head, body


BENCH_PHASES = (("gains_tubes", "gains + tubes"), ("cycle", "cycle"),
                ("cycle_cpu", "cycle CPU"))
# before's bench flew remark3 own-stage only at the default tube_gains (infinite-tail)
BEFORE_LABELS = {"st-mpc/own-stage": "st-mpc/own-stage/infinite-tail"}


def bench_rows():
    """`tube_gains_bench/<scenario>-<before|after>-<round>.json` (run_bench.sh): per
    scenario and variant, the median over rounds of each round's median and p99 (with the
    rounds' range), before -> after and the ratio of the medians; the load average (1 min)
    at the start and end of every run."""
    import statistics

    runs_by = {}
    loads = []
    for path in sorted((ROOT / "tube_gains_bench").glob("*.json")):
        # <scenario>-<before|after>-<round>: a numbered round of run_bench.sh, or a named
        # single run (quiet-end, ...) that is kept apart from the rounds' medians
        scenario, tree, rnd = re.fullmatch(r"(.+)-(before|after)-(.+)", path.stem).groups()
        if not rnd.isdigit():
            scenario = f"{scenario} ({rnd})"
        report = json.loads(path.read_text())
        for label, entry in report.items():
            if label.startswith("st-mpc"):
                label = BEFORE_LABELS.get(label, label) if tree == "before" else label
                runs_by.setdefault((scenario, label), {}).setdefault(tree, []).append(entry)
        text = path.with_suffix(".txt").read_text().splitlines()
        load = [line.split("load average:")[1].split(",")[0].strip()
                for line in (text[0], text[-1]) if "load average:" in line]
        loads.append(f"{scenario} {tree} {rnd}: {' -> '.join(load)}")

    def value(entries, phase, stat):
        if not entries:
            return None, ""
        v = [e[phase][f"{stat}_ms"] for e in entries]
        spread = f" [{min(v):.2f}-{max(v):.2f}]" if len(v) > 1 else ""
        return statistics.median(v), spread

    body = []
    for (scenario, label), trees in sorted(runs_by.items()):
        b, a = trees.get("before", []), trees.get("after", [])
        row = [scenario, label.removeprefix("st-mpc/"), f"{len(b)} / {len(a)}"]
        for phase, _ in BENCH_PHASES:
            for stat in ("median", "p99"):
                (vb, sb), (va, sa) = value(b, phase, stat), value(a, phase, stat)
                cell = f"{vb:.3f}{sb}" if vb is not None else "-"
                cell += f" -> {va:.3f}{sa}" if va is not None else " -> -"
                if vb and va and stat == "median":
                    cell += f" (**{va / vb:.2f}**)"
                row.append(cell)
        body.append(row)
    head = ["scenario", "st-mpc, tube_gains", "rounds before / after"]
    for _, name in BENCH_PHASES:
        head += [f"{name} median before -> after (ratio)", f"{name} p99"]
    return head, body, loads


def main():
    print("<!-- generated by docs/results/tube_gains_tables.py -->")
    print("## Coverage of the input tubes per tube_gains (`flightctl coverage`)\n")
    print(table(*coverage_rows()))
    head, body = zoro_rows()
    if body:
        print("\n## zoRO's fixed gain is a receding gain (issue 14 section 4)\n")
        print("zoRO propagates its covariance with one K at every stage: F_{0|0} of the "
              "MPC regulating hover, i.e. the first gain of a full horizon, which is what "
              "`receding` and `infinite-tail` give every stage. Its tail holds as theirs "
              "does and the paper's future gains do not (`sh "
              "docs/results/run_zoro_coverage.sh`: `flightctl coverage --controller zoro "
              "--samples 50`); its head is under-covered instead, since a hover gain "
              "ignores the active bounds and the trajectory's own linearisation. The "
              "track-B row is the previous session's (30 samples); its 50-sample re-run and "
              "the aperture's did not finish on the loaded machine.\n")
        print(table(head, body))
    if list((ROOT / "tube_gains_bench").glob("*.json")):
        head, body, loads = bench_rows()
        print("\n## Cost of gains + tubes, before (main at db00064) and after (issue 14 "
              "section 2)\n")
        print("`sh docs/results/tube_gains_bench/run_bench.sh BEFORE 3 AFTER` (each round: "
              "`flightctl bench --scenario S --controllers st-mpc,st-mpc/own-stage --horizon "
              "25 --repeat 3 --tube-gains paper,infinite-tail,receding`, before then after, "
              "track-A then aperture); ms, the median over the rounds of each round's figure "
              "[range over the rounds]. Wall time on a shared 2-core VM (its p99 is the "
              "scheduler's: other jobs take the CPU mid-cycle), the load average of each "
              "run below; `cycle CPU` is the cycle's thread CPU time. Before flew "
              "own-stage only at the default tube_gains (infinite-tail).\n")
        print(table(head, body))
        print("\nLoad average (1 min) at the start -> end of each run: " + "; ".join(loads)
              + ".")
    print("\n## Table V, track-B, per tube_gains\n")
    print(tracking())
    print("\n## Table VI, aperture, per tube_gains\n")
    print(aperture())


if __name__ == "__main__":
    main()
