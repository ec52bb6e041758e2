"""DIR/summary.md and DIR/summary.csv in the layout of Tables V and VI."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from flightctl.campaign.grid import describe_grid
from flightctl.campaign.metrics import aperture_metrics, controllers_in, grid_rows, tracking_metrics
from flightctl.campaign.store import CampaignStore

NAMES = {"mpc": "MPC", "st-mpc": "ST-MPC", "st-mpc-lqr": "ST-MPC-LQR", "zoro": "zoRO"}
ORDER = ("st-mpc", "mpc", "st-mpc-lqr", "zoro")


def method_name(kind: str) -> str:
    return NAMES.get(kind, kind)


def ordered(kinds) -> list[str]:
    return sorted(kinds, key=lambda k: (ORDER.index(k) if k in ORDER else len(ORDER), k))


def _f(v: float, digits: int) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _pm(m, s, digits) -> str:
    return f"{_f(m, digits)} (±{_f(s, digits)})"


def settings_of(ident: dict) -> dict:
    ctrl = ident["resolved_scenario"]["controller"]
    return {"N": ctrl["horizon"], "Q_v": ctrl["weights"]["velocity"][0]}


def tracking_table(rows, case: str) -> tuple[list[str], list[list[str]], list[dict]]:
    met = tracking_metrics(rows)
    head = ["Case", "Method", "RMSE deviation [m] mean (± std)", "Maximum deviation [m]",
            "Nominal RMSE [m]", "Cumul. state cost", "Cumul. input cost", "Failed runs"]
    body, records = [], []
    for kind in ordered(met):
        m = met[kind]
        body.append([case, method_name(kind), _pm(m["rmse_deviation_mean"],
                                                  m["rmse_deviation_std"], 3),
                     _f(m["max_deviation"], 3), _f(m["nominal_rmse"], 3),
                     _pm(m["state_cost_mean"], m["state_cost_std"], 0),
                     _pm(m["input_cost_mean"], m["input_cost_std"], 0),
                     f"{m['failures']}/{m['runs']}"])
        records.append({"case": case, "method": method_name(kind), **m})
    return head, body, records


def aperture_table(rows, settings: dict) -> tuple[list[str], list[list[str]], list[dict]]:
    met = aperture_metrics(rows)
    head = ["Method", "N", "Q_v", "Success P_ie [%]", "P_nie (P_nie,nbs) [%]", "total [%]",
            "t_p [s] mean (± std)", "n(t_p)", "failures"]
    body, records = [], []
    for kind in ordered(met):
        m = met[kind]
        fails = ", ".join(f"{k} {v}" for k, v in sorted(m["failures"].items())) or "-"
        body.append([method_name(kind), str(settings["N"]), f"{settings['Q_v']:g}",
                     _f(m["success_ie"], 1),
                     f"{_f(m['success_nie'], 1)} ({_f(m['success_nie_nbs'], 1)})",
                     _f(m["success_total"], 1), _pm(m["tp_mean"], m["tp_std"], 3),
                     str(m["n_tp"]), fails])
        rec = {"method": method_name(kind), **settings,
               **{k: v for k, v in m.items() if k != "failures"},
               "failures": ";".join(f"{k}={v}" for k, v in sorted(m["failures"].items()))}
        records.append(rec)
    return head, body, records


def markdown(head, body) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def write_csv(path: Path, records: list[dict]) -> None:
    if not records:
        path.write_text("")
        return
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(records[0]), lineterminator="\n")
    writer.writeheader()
    for r in records:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    path.write_text(buf.getvalue())


def _header(store: CampaignStore, ident: dict, rows) -> list[str]:
    sessions = store.sessions()
    last = sessions[-1] if sessions else {}
    g = grid_rows(rows)
    kinds = controllers_in(rows)
    n_in = sum(r["inside"] for r in grid_rows(rows, kinds[0])) if kinds else 0
    n_pts = len(grid_rows(rows, kinds[0])) if kinds else 0
    methods = ", ".join(method_name(k) for k in ident["controllers"])
    lines = [f"# Campaign {ident['scenario']}: {methods}",
             "", "```", last.get("command", "(command not recorded)"), "```", "",
             f"- flightctl {last.get('version', '?')}, git commit {last.get('commit', '?')}"
             + (" (with uncommitted changes in flightctl/ or sitl/)" if last.get("dirty")
                else ""),
             f"- {describe_grid(ident['grid'])} with dp_max = "
             f"{ident['param_deviation_max']} (gx, gy, gz [m], m_p [kg]); "
             f"{n_pts} points per controller, {n_in} inside E_p (P_ie), "
             f"{n_pts - n_in} outside (P_nie)",
             f"- settings overridden with --set: {ident['set'] or 'none'}",
             f"- {len(g)} grid runs + nominal + example (dp = {ident['example_dp']}) stored"]
    commits = sorted({s.get("commit") for s in sessions if s.get("runs_executed")})
    if len(commits) > 1:
        lines.append(f"- NOTE: runs were made by several commits: {', '.join(commits)}")
    for s in sessions:
        if s.get("runs_executed"):
            rps = s.get("runs_per_s_per_core")
            lines.append(f"- session {s['started']}: {s['runs_executed']} runs in "
                         f"{s['wall_s']:.0f} s on {s['backend']}"
                         + (f", {rps:.3f} runs/s/core" if rps else "")
                         + (f" (flights used {s['cpu_s']:.0f} CPU s: "
                            f"{s['runs_per_cpu_s']:.3f} runs per CPU second)"
                            if s.get("runs_per_cpu_s") else ""))
    return lines + [""]


def provenance_columns(store: CampaignStore, ident: dict) -> dict:
    """Columns that say where a summary row came from: the version and commit of the last
    session that flew runs, its library versions, and the fingerprint of the fully resolved
    settings (stored in full in campaign.json)."""
    sessions = [s for s in store.sessions() if s.get("runs_executed")] or store.sessions()
    last = sessions[-1] if sessions else {}
    deps = last.get("dependencies") or {}
    return {"flightctl_version": last.get("version", ""), "commit": last.get("commit", ""),
            "dependencies": "; ".join(f"{k} {v}" for k, v in deps.items()),
            "settings_sha256": ident.get("scenario_sha256", "")}


def write_summary(out: str | Path) -> dict:
    """Write DIR/summary.md and DIR/summary.csv from DIR/runs.csv; return the records."""
    store = CampaignStore(out)
    ident = store.load_identity()
    rows = store.rows()
    kind = ident["resolved_scenario"]["kind"]
    lines = _header(store, ident, rows)
    if kind == "aperture":
        head, body, records = aperture_table(rows, settings_of(ident))
        lines += ["## Table VI: success rate and time to pass the aperture", "",
                  markdown(head, body),
                  "P_nie,nbs: points outside E_p where this controller or standard MPC "
                  "fails. t_p over grid runs that succeed for both this controller and "
                  "standard MPC. A run fails on an aperture violation, a ground collision, "
                  "divergence, a QP failure (footnote 8) or if it never passes. Std: "
                  "population (ddof 0).", ""]
    else:
        head, body, records = tracking_table(rows, ident["scenario"])
        lines += ["## Table V: position error and cost while tracking", "",
                  markdown(head, body),
                  "Deviation: ||r - r_nom|| sample by sample against the same controller's "
                  "nominal closed loop (dp = 0), footnote 7; RMSE per run, then mean and "
                  "(population) std over the grid; maximum over all runs and samples. "
                  "Nominal RMSE: the nominal run against r_d. Costs: (35) with unit weight "
                  "per sample, summed over the flight.", ""]
    plots = sorted(p.name for p in Path(out).glob("*.png"))
    if plots:
        lines += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    (Path(out) / "summary.md").write_text("\n".join(lines))
    where = provenance_columns(store, ident)
    write_csv(Path(out) / "summary.csv", [{**r, **where} for r in records])
    return {"records": records, "markdown": "\n".join(lines)}


def write_combined_aperture(dirs, out: str | Path) -> list[dict]:
    """Table VI over several aperture campaigns (one per setting) into out/summary.md/.csv."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    all_body, all_records, sources = [], [], []
    per_setting = []
    for d in dirs:
        store = CampaignStore(d)
        ident = store.load_identity()
        settings = settings_of(ident)
        head, body, records = aperture_table(store.rows(), settings)
        where = provenance_columns(store, ident)
        all_body += body
        all_records += [{**r, **where} for r in records]
        per_setting.append((settings, records))
        last = (store.sessions() or [{}])[-1]
        sources.append(f"- `{Path(d).name}`: `{last.get('command', '?')}` "
                       f"(commit {last.get('commit', '?')[:12]})")
    # paper layout: grouped by method, then N, then Q_v
    order = {method_name(k): i for i, k in enumerate(ORDER)}
    keyed = sorted(zip(all_body, all_records, strict=True),
                   key=lambda br: (order.get(br[1]["method"], 99), br[1]["N"], br[1]["Q_v"]))
    lines = ["# Table VI: aperture campaigns", "", *sources, "",
             markdown(head, [b for b, _ in keyed])]
    (out / "summary.md").write_text("\n".join(lines))
    write_csv(out / "summary.csv", [r for _, r in keyed])
    return per_setting


def write_combined_tracking(dirs, out: str | Path) -> list[dict]:
    """Table V over several tracking campaigns (one per trajectory) into out/summary.*."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    body, records, sources = [], [], []
    for d in dirs:
        store = CampaignStore(d)
        ident = store.load_identity()
        head, b, r = tracking_table(store.rows(), ident["scenario"])
        where = provenance_columns(store, ident)
        body += b
        records += [{**x, **where} for x in r]
        last = (store.sessions() or [{}])[-1]
        sources.append(f"- `{Path(d).name}`: `{last.get('command', '?')}` "
                       f"(commit {last.get('commit', '?')[:12]})")
    lines = ["# Table V: tracking campaigns", "", *sources, "", markdown(head, body)]
    (out / "summary.md").write_text("\n".join(lines))
    write_csv(out / "summary.csv", records)
    return records
