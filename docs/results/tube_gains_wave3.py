"""Issue 14 section 4: Tables V and VI per tube_gains value (and remark3 own-stage), every
controller with tubes, side by side on one grid, from the coarse-grid campaigns of
docs/results/wave3/tube-gains/<table>/<variant>/ (flown by run_wave3.sh in that folder).

    python docs/results/tube_gains_wave3.py [--copy-from CAMPAIGN_ROOT]

--copy-from first copies every <table>/<variant>/ of CAMPAIGN_ROOT that has a runs.csv
(campaign.json, runs.csv, sessions.jsonl, summary.*; not series/, 3.3 MB a folder) into
this tree, so a campaign still flying is read from a copy and never written to (reading a
table may truncate a half-written last line). Then writes
docs/results/wave3/tube-gains/README.md, with choice.md (hand-written) at its end. The
metrics are the campaign's own (flightctl.campaign.metrics, as in each folder's
summary.md); P_nie,nbs and t_p of every variant are taken against the standard-MPC runs of
the `baselines` folder (or `mpc`) of the same table,
point by point on the same grid indices (checked: same grid, same dp_max).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from tube_gains_tables import coverage_records, f, table

from flightctl.campaign.grid import describe_grid
from flightctl.campaign.metrics import aperture_metrics, grid_rows, tracking_metrics
from flightctl.campaign.store import CampaignStore
from flightctl.campaign.tables import method_name

ROOT = Path(__file__).resolve().parent / "wave3" / "tube-gains"
TRACKING = ("track-A", "track-B", "track-A-yaw", "track-B-yaw")
APERTURE = tuple(f"aperture-N{n}-Qv{q}" for n in (25, 35) for q in ("0.02", "0.05"))
# (folder, controller, label); the folder's campaign.json says what it flew
VARIANTS = (("paper", "st-mpc", "paper"),
            ("infinite-tail", "st-mpc", "infinite-tail, all-stages (the default before)"),
            ("receding", "st-mpc", "receding"),
            ("own-stage", "st-mpc", "infinite-tail + remark3 own-stage (default)"),
            ("lqr-paper", "st-mpc-lqr", "paper"),
            ("lqr-infinite-tail", "st-mpc-lqr", "infinite-tail (default)"),
            ("lqr-receding", "st-mpc-lqr", "receding"),
            ("baselines-zoro", "zoro", "(fixed K)"),
            ("baselines", "mpc", "(no tubes)"),
            ("mpc", "mpc", "(no tubes)"))
# `mpc`: standard MPC alone on the aperture (run_mpc_baselines.sh), the baseline of
# P_nie,nbs and t_p until `baselines` (flown last by run_wave3.sh) has it
COPIED = ("campaign.json", "runs.csv", "sessions.jsonl", "summary.md", "summary.csv")
GRID_POINTS = 81


def copy_from(source: Path) -> list[str]:
    copied = []
    for runs in sorted(source.glob("*/*/runs.csv")):
        folder = runs.parent
        dest = ROOT / folder.relative_to(source)
        dest.mkdir(parents=True, exist_ok=True)
        for name in COPIED:
            if (folder / name).exists():
                shutil.copy2(folder / name, dest / name)
        copied.append(str(folder.relative_to(source)))
    return copied


class Campaign:
    """One <table>/<variant> folder, read with the campaign's own store."""

    def __init__(self, path: Path):
        store = CampaignStore(path)
        self.path = path
        self.ident = store.load_identity()
        self.rows = store.rows()
        self.sessions = [s for s in store.sessions() if s.get("runs_executed")]
        ctrl = self.ident["resolved_scenario"]["controller"]
        self.tube_gains, self.remark3 = ctrl.get("tube_gains"), ctrl.get("remark3")

    def runs(self, kind: str) -> int:
        return len(grid_rows(self.rows, kind))


def load(table_name: str) -> dict[str, Campaign]:
    out = {}
    for folder in sorted({v[0] for v in VARIANTS}):
        path = ROOT / table_name / folder
        if (path / "runs.csv").exists() and (path / "campaign.json").exists():
            out[folder] = Campaign(path)
    return out


def check_same_grid(campaigns) -> tuple:
    keys = {(tuple(c.ident["grid"]), tuple(c.ident["param_deviation_max"]))
            for c in campaigns}
    if len(keys) > 1:
        sys.exit(f"campaigns on different grids or dp_max: {sorted(keys)}")
    return keys.pop() if keys else (None, None)


def _done(c: Campaign, kind: str) -> str:
    n = c.runs(kind)
    return f"{n}" + ("" if n >= GRID_POINTS else f" of {GRID_POINTS} (partial)")


def _variant_ok(c: Campaign, folder: str, kind: str) -> bool:
    """What campaign.json says was flown is what the label says (no silent mislabel)."""
    if kind not in c.ident["controllers"]:
        return False
    if folder in ("baselines", "baselines-zoro", "mpc"):
        return True
    want_tg = folder.removeprefix("lqr-").replace("own-stage", "infinite-tail")
    want_r3 = "own-stage" if folder == "own-stage" else "all-stages"
    if (c.tube_gains, c.remark3) != (want_tg, want_r3):
        sys.exit(f"{c.path}: flew tube_gains={c.tube_gains} remark3={c.remark3}, "
                 f"not what {folder} means")
    return True


def envelope_cell(rows, kind) -> str:
    g = grid_rows(rows, kind)
    failed = sum(1 for r in g if not r["success"]
                 and r["failure_reason"].startswith("envelope"))
    touched = sum(1 for r in g if r["envelope_violations"])
    return f"{failed} / {touched}"


def failures_cell(rows, kind) -> str:
    reasons = {}
    for r in grid_rows(rows, kind):
        if not r["success"]:
            key = r["failure_reason"].split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    return ", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) or "-"


def variants(campaigns: dict[str, Campaign]):
    """(folder, kind, label, campaign) of what landed; standard MPC once: from `baselines`
    once complete there, else from `mpc`."""
    base = campaigns.get("baselines")
    mpc_in_base = base is not None and base.runs("mpc") >= GRID_POINTS
    for folder, kind, label in VARIANTS:
        c = campaigns.get(folder)
        if c is None or not _variant_ok(c, folder, kind):
            continue
        if kind == "mpc" and (folder == "mpc") == mpc_in_base:
            continue
        yield folder, kind, label, c


def tracking_rows(name: str, campaigns: dict[str, Campaign]):
    body, summary = [], {}
    for folder, kind, label, c in variants(campaigns):
        if c is None or not _variant_ok(c, folder, kind):
            continue
        m = tracking_metrics(c.rows, [kind])[kind]
        body.append([name, method_name(kind), label,
                     f"{f(m['rmse_deviation_mean'], 4)} (±{f(m['rmse_deviation_std'], 4)})",
                     f(m["max_deviation"], 3), f(m["nominal_rmse"], 4),
                     f"{f(m['state_cost_mean'], 0)} (±{f(m['state_cost_std'], 0)})",
                     f"{f(m['input_cost_mean'], 0)} (±{f(m['input_cost_std'], 0)})",
                     f"{m['failures']}/{_done(c, kind)}", failures_cell(c.rows, kind),
                     envelope_cell(c.rows, kind)])
        summary[(kind, folder)] = (f"{f(m['rmse_deviation_mean'], 4)} / "
                                   f"{f(m['max_deviation'], 3)} / {m['failures']}"
                                   + ("" if c.runs(kind) >= GRID_POINTS
                                      else f" ({c.runs(kind)} runs)"))
    return body, summary


def aperture_rows(name: str, campaigns: dict[str, Campaign]):
    body, summary = [], {}
    base = [c for folder, kind, _, c in variants(campaigns) if kind == "mpc"]
    mpc = [r for r in base[0].rows if r["controller"] == "mpc"] if base else []
    complete_base = bool(base) and base[0].runs("mpc") >= GRID_POINTS
    for folder, kind, label, c in variants(campaigns):
        rows = c.rows if kind == "mpc" else (
            [r for r in c.rows if r["controller"] == kind] + mpc)
        m = aperture_metrics(rows, [kind])[kind]
        settings = c.ident["resolved_scenario"]["controller"]
        tp = f"{f(m['tp_mean'], 3)} (±{f(m['tp_std'], 3)})"
        if not complete_base and kind != "mpc":
            tp += " (own successes: no MPC baseline yet)" if not mpc else " (partial MPC)"
        body.append([method_name(kind), label, str(settings["horizon"]),
                     f"{settings['weights']['velocity'][0]:g}",
                     f"{f(m['success_ie'])} (n {m['n_ie']})",
                     f"{f(m['success_nie'])} ({f(m['success_nie_nbs'])}, n {m['n_nie_nbs']})",
                     f(m["success_total"]), tp, _done(c, kind),
                     ", ".join(f"{k} {v}" for k, v in sorted(m["failures"].items())) or "-"])
        summary[(kind, folder)] = (f"{f(m['success_ie'])} / {f(m['success_total'])}"
                                   + ("" if c.runs(kind) >= GRID_POINTS
                                      else f" ({c.runs(kind)} runs)"))
    return body, summary


def side_by_side(names, summaries) -> tuple[list[str], list[list[str]]]:
    body = []
    for folder, kind, label in VARIANTS:
        cells = [summaries[n].get((kind, folder), "-") for n in names]
        if any(c != "-" for c in cells):
            body.append([method_name(kind), label, *cells])
    return ["Method", "tube_gains"] + list(names), body


COVERAGE_SETTINGS = (("infinite-tail", "all-stages", "infinite-tail, all-stages"),
                     ("infinite-tail", "own-stage", "infinite-tail + own-stage (default)"),
                     ("receding", "all-stages", "receding"), ("paper", "all-stages", "paper"))


def coverage_side_by_side():
    """Whole horizon and worst single stage per case, ST-MPC, per setting; the target of
    the default: >= 95 % and >= 90 % (issue 14 section 3)."""
    rec = {(r["scenario"], round(r["at_s"], 3), r["tube_gains"], r["remark3"]): r
           for r in coverage_records() if r["controller"] == "st-mpc"}
    cases = sorted({(s, t) for s, t, _, _ in rec})
    body = []
    for s, t in cases:
        row = [s, f"{t:.1f}"]
        for tg, r3, _ in COVERAGE_SETTINGS:
            r = rec.get((s, t, tg, r3))
            if r is None:
                row.append("-")
                continue
            worst = min(r["per_stage"][1:])
            met = r["overall"] >= 0.95 and worst >= 0.90
            cell = f"{f(100 * r['overall'])} / {f(100 * worst)}"
            cell += "" if met else " (misses)"
            row.append(cell + (f"; {r['failed']} of {r['samples'] + r['failed']} sample "
                               "flights failed" if r["failed"] else ""))
        body.append(row)
    head = ["scenario", "t [s]"] + [f"{label}: whole / worst stage [%]"
                                    for _, _, label in COVERAGE_SETTINGS]
    return head, body


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--copy-from", type=Path, help="campaign root to copy the folders from")
    args = p.parse_args(argv)
    if args.copy_from:
        copied = copy_from(args.copy_from)
        print(f"copied {len(copied)} folders from {args.copy_from}", file=sys.stderr)
    loaded = {name: load(name) for name in TRACKING + APERTURE}
    grids = {kind: check_same_grid([c for n in names for c in loaded[n].values()])
             for kind, names in (("tracking", TRACKING), ("aperture", APERTURE))}
    grid = grids["tracking"][0] or grids["aperture"][0]
    if {g for g, _ in grids.values() if g} != {tuple(grid)} if grid else set():
        sys.exit(f"tracking and aperture tables on different grids: {grids}")
    per_folder = [s["commit"][:12] for cs in loaded.values() for c in cs.values()
                  for s in c.sessions]
    commits = sorted(set(per_folder))
    campaign_commit = max(commits, key=per_folder.count) if commits else "?"
    lines = [
        "<!-- generated by docs/results/tube_gains_wave3.py -->",
        "# Tables V and VI per tube_gains (issue 14 section 4), coarse grid", "",
        "Flown by `sh run_wave3.sh` (this folder; from a checkout of main at "
        f"{campaign_commit}, niced, 2 workers); tables by `python "
        "docs/results/tube_gains_wave3.py --copy-from "
        "/work/wt/camp3/docs/results/wave3/tube-gains` (folders without `series/`; "
        "every campaign's command is in its `sessions.jsonl` and `summary.md`).", "",
        f"**The grid is the coarse one**: {describe_grid(grid) if grid else '?'}, dp_max = "
        f"{list(grids['tracking'][1] or ['?'])} on the tracking tables, "
        f"{list(grids['aperture'][1] or ['?'])} on the aperture (gx, gy, gz [m], m_p [kg]), "
        f"{GRID_POINTS} points, 9 inside E_p (P_ie), the same points for every controller "
        "and variant of a table. The full 450-point grid for 7 "
        "variants x 8 tables is about 6 h of this 2-core machine; the full-grid rows of "
        "today's default are in docs/results/wave2 and docs/results/tube_gains.md. With 9 "
        "points inside E_p one P_ie failure is 11 points.", "",
        "Variants: ST-MPC and ST-MPC-LQR with `--set tube_gains=paper | infinite-tail | "
        "receding`, ST-MPC with `--set tube_gains=infinite-tail --set remark3=own-stage`; "
        "zoRO (fixed K: already a receding gain) once per table (`baselines-zoro`), "
        "standard MPC once per table (`mpc`: `sh run_mpc_baselines.sh` on the aperture, "
        "from a tree whose flightctl/ and config/ are main 81f337b's, the same flights; the "
        "tracks from 81f337b), the baseline of P_nie,nbs and t_p. The default named in the "
        "labels is today's (remark3 own-stage since these tables, choice below); the "
        "campaigns name every setting explicitly, so they stay what they are. Each folder's "
        "campaign.json is checked to have flown what its label says.", ""]
    if len(commits) > 1:
        where = {k: sorted({f"{n}/{c.path.name}" for n, cs in loaded.items()
                            for c in cs.values() for s in c.sessions if s["commit"][:12] == k})
                 for k in commits}
        lines += ["NOTE: runs from several commits: " + "; ".join(
            f"{k}: {', '.join(v) if len(v) <= 4 else f'{len(v)} folders'}"
            for k, v in where.items()), ""]

    summaries, full = {}, []
    for name in TRACKING:
        body, summaries[name] = tracking_rows(name, loaded[name])
        full += body
    head, body = side_by_side(TRACKING, summaries)
    lines += ["## Table V side by side: RMSE deviation mean [m] / maximum deviation [m] / "
              "failed runs", "", table(head, body), ""]
    ap_summ, ap_full = {}, []
    for name in APERTURE:
        body, ap_summ[name] = aperture_rows(name, loaded[name])
        ap_full += body
    head, body = side_by_side(APERTURE, ap_summ)
    lines += ["## Table VI side by side: success P_ie / total [%]", "", table(head, body), ""]
    head, body = coverage_side_by_side()
    lines += ["## Coverage of the input tubes per setting (`flightctl coverage`, 50 samples)",
              "", "Whole horizon (stages 1-24) / worst single stage, ST-MPC; `(misses)`: "
              "below the default's target (>= 95 % whole horizon, >= 90 % every stage). "
              "All rows: docs/results/tube_gains.md.", "", table(head, body), ""]
    lines += ["## Table V, every column", "",
              table(["Case", "Method", "tube_gains", "RMSE deviation [m] mean (± std)",
                     "Maximum deviation [m]", "Nominal RMSE [m]", "Cumul. state cost",
                     "Cumul. input cost", "Failed runs", "failures",
                     "envelope: failed / runs with violations"], full), "",
              "Deviation: ||r - r_nom|| against the same controller's nominal closed loop; "
              "RMSE per run, then mean and population std over the grid; maximum over all "
              "runs and samples (flightctl.campaign.metrics, as summary.md).", ""]
    lines += ["## Table VI, every column", "",
              table(["Method", "tube_gains", "N", "Q_v", "Success P_ie [%]",
                     "P_nie (P_nie,nbs) [%]", "total [%]", "t_p [s] mean (± std)", "runs",
                     "failures"], ap_full), "",
              "P_nie,nbs: points outside E_p where this controller or standard MPC (the "
              "`mpc` folder, same grid indices) fails; t_p over the grid points both "
              "pass.", ""]
    notes = ROOT / "choice.md"   # hand-written: the choice of the default from these tables
    if notes.exists():
        lines += [notes.read_text()]
    out = ROOT / "README.md"
    out.write_text("\n".join(lines))
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
