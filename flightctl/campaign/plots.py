"""The campaign figures (matplotlib, Agg, PNG), one style for all: Fig. 4 trajectory spread
(failed runs marked), Fig. 5 rotor commands of the example dp as held steps with the
nominal and tightened bounds per rotor, Fig. 6 deviation mean +- std over time, and the
aperture success rates with counts."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from flightctl.campaign.metrics import deviation_over_time, grid_rows
from flightctl.campaign.store import CampaignStore
from flightctl.campaign.tables import method_name, ordered

COLORS = {"st-mpc": "tab:blue", "mpc": "tab:red", "zoro": "tab:green",
          "st-mpc-lqr": "tab:purple"}
FAILED_COLOR = "0.15"
STYLE = {"font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8, "legend.fontsize": 7,
         "xtick.labelsize": 7, "ytick.labelsize": 7, "axes.grid": True, "grid.alpha": 0.3,
         "grid.linewidth": 0.5, "axes.spines.top": False, "axes.spines.right": False,
         "figure.dpi": 110, "savefig.dpi": 130, "savefig.bbox": "tight"}
ROTOR_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@contextlib.contextmanager
def _figure(*args, **kwargs):
    """plt.subplots(*args, **kwargs) in the campaign style; yields (plt, fig, axes)."""
    plt = _plt()
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(*args, **kwargs)
        yield plt, fig, axes
    plt.close(fig)


def _failure_text(row: dict | None) -> str:
    """'FAILED (reason)' for a failed run's row, '' for a successful or unknown one."""
    if row is None or row["success"]:
        return ""
    return f"FAILED ({row['failure_reason'] or 'no pass'})"


def plot_spread(store: CampaignStore, ident: dict, rows, path: Path) -> None:
    """Fig. 4: every grid trajectory per controller (successful in the controller's colour,
    failed in black with an x where the run ended), the nominal run, r_d dashed."""
    kinds = ordered(ident["controllers"])
    aperture = ident["resolved_scenario"]["kind"] == "aperture"
    with _figure(1, len(kinds), figsize=(4.2 * len(kinds), 3.8), squeeze=False,
                 subplot_kw={} if aperture else {"projection": "3d"}) as (plt, fig, axes):
        for ax, kind in zip(axes[0], kinds, strict=True):
            runs = [r for r in grid_rows(rows, kind) if store.has_series(kind, r["run"])]
            alpha = min(0.6, max(0.05, 10.0 / max(1, len(runs))))
            failed = [r for r in runs if not r["success"]]
            for r in sorted(runs, key=lambda r: not r["success"]):  # failed drawn on top
                pos = store.series(kind, r["run"])["r"]
                ok = r["success"]
                style = dict(color=COLORS.get(kind, "gray") if ok else FAILED_COLOR,
                             alpha=alpha if ok else min(0.8, 2 * alpha), lw=0.6)
                xy = (pos[:, 0], pos[:, 2]) if aperture else (pos[:, 0], pos[:, 1], pos[:, 2])
                ax.plot(*xy, **style)
                if not ok:
                    ax.plot(*[[c[-1]] for c in xy], "x", color=FAILED_COLOR, ms=3, alpha=0.8)
            ax.plot([], [], color=COLORS.get(kind, "gray"),
                    label=f"succeeded ({len(runs) - len(failed)})")
            ax.plot([], [], color=FAILED_COLOR, marker="x", ms=3, label=f"failed ({len(failed)}),"
                    " x: end")
            if store.has_series(kind, "nominal"):
                s = store.series(kind, "nominal")
                ref = s["rd"]
                if aperture:
                    ax.plot(s["r"][:, 0], s["r"][:, 2], "k", lw=1.2, label="nominal")
                    ap = ident["resolved_scenario"]["aperture"]
                    x0, x1 = ap["x_range"]
                    zc, hz = ap["center_z"], ap["half_height"]
                    for z0, z1 in ((zc + hz, zc + hz + 0.5), (zc - hz - 0.5, zc - hz)):
                        ax.fill_between([x0, x1], z0, z1, color="0.5", alpha=0.6, lw=0)
                else:
                    ax.plot(s["r"][:, 0], s["r"][:, 1], s["r"][:, 2], "k", lw=1.2,
                            label="nominal")
                    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=0.8,
                            label="reference r_d")
            ax.set_xlabel("x [m]")
            if aperture:
                ax.set_ylabel("z [m]")
            else:
                ax.set_ylabel("y [m]")
                ax.set_zlabel("z [m]")
            ax.set_title(method_name(kind))
            ax.legend(loc="upper left")
        fig.suptitle(f"{ident['scenario']}: trajectories over "
                     f"{len(grid_rows(rows, kinds[0]))} parameter perturbations")
        fig.savefig(path)


def plot_example(store: CampaignStore, ident: dict, path: Path, rows=None) -> None:
    """Fig. 5: per controller and rotor, the commanded rotor speed of the example dp as held
    steps, with the nominal bounds and (where the campaign stored them) the tightened bounds
    of the next prediction's first tightened stage, sqrt((u_max - rho_1) s), sqrt((u_min +
    rho_1) s); below, the deviation from the nominal closed loop. A failed example run says
    so in its panel titles and ends with an x."""
    kinds = [k for k in ordered(ident["controllers"]) if store.has_series(k, "example")]
    if not kinds:
        return
    rows = rows if rows is not None else store.rows()
    example = {r["controller"]: r for r in rows if r["run"] == "example"}
    veh = ident["resolved_scenario"]["vehicle"]
    scale = veh["input_scale_rad2_s2"]
    w_min, w_max = veh["rotor_speed_min_rad_s"], veh["rotor_speed_max_rad_s"]
    u_min, u_max = w_min ** 2 / scale, w_max ** 2 / scale
    dt = ident["resolved_scenario"]["controller"]["dt_s"]
    n = len(kinds)
    with _figure(n + 1, 4, figsize=(11, 1.9 * n + 2.6), sharex=True, squeeze=False,
                 layout="constrained") as (plt, fig, axes):
        any_tight = False
        for row_i, kind in enumerate(kinds):
            s = store.series(kind, "example")
            t = np.asarray(s["t"])
            omega = np.sqrt(np.maximum(s["u"], 0.0) * scale)
            t_steps = np.r_[t, t[-1] + dt]           # each command is held for one period
            rho = s.get("rho_stage1")
            failed = _failure_text(example.get(kind))
            for i in range(4):
                ax = axes[row_i, i]
                ax.stairs(omega[:, i], t_steps, color=ROTOR_COLORS[i], lw=1.0,
                          label="command (held one period)", baseline=None)
                ax.axhline(w_max, color="0.35", ls="--", lw=0.8, label="nominal bounds")
                ax.axhline(w_min, color="0.35", ls="--", lw=0.8)
                if rho is not None and np.any(rho[:, i] > 0):
                    any_tight = True
                    hi = np.sqrt(np.maximum(u_max - rho[:, i], 0.0) * scale)
                    lo = np.sqrt(np.maximum(u_min + rho[:, i], 0.0) * scale)
                    ax.stairs(hi, t_steps, color="k", lw=0.8, ls=":", baseline=None,
                              label="tightened bounds (stage 1 of the plan made at t)")
                    ax.stairs(lo, t_steps, color="k", lw=0.8, ls=":", baseline=None)
                if failed:
                    ax.plot(t_steps[-1], omega[-1, i], "x", color=FAILED_COLOR, ms=5,
                            label="run ended (failed)")
                ax.set_title(f"rotor {i}", loc="right")
            axes[row_i, 0].set_ylabel(f"{method_name(kind)}\nrotor speed [rad/s]",
                                      color="firebrick" if failed else "black")
            if failed:
                reason = example[kind]["failure_reason"].split(":")[0] or "no pass"
                axes[row_i, 0].set_title(f"FAILED at t = {t_steps[-1]:.2f} s ({reason})",
                                         loc="left", color="firebrick", fontsize=7)
        handles, labels = [], []
        for ax in axes[:n].ravel():
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        if not any_tight:
            labels.append("(no tightened bounds: standard MPC, or not stored by this "
                          "campaign)")
            handles.append(plt.Line2D([], [], color="none"))
        fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(labels)),
                   frameon=False)
        gs = axes[n, 0].get_gridspec()
        for ax in axes[n]:
            ax.remove()
        ax = fig.add_subplot(gs[n, :], sharex=axes[0, 0])
        for a in axes[n - 1]:
            a.tick_params(labelbottom=True)
        for kind in kinds:
            s = store.series(kind, "example")
            te = s["t"][:len(s["e"])]
            failed = _failure_text(example.get(kind))
            ax.plot(te, s["e"], color=COLORS.get(kind),
                    label=method_name(kind) + (" (failed, x: end)" if failed else ""))
            if failed and len(te):
                ax.plot(te[-1], s["e"][-1], "x", color=COLORS.get(kind), ms=5)
        ax.set_ylabel("||r - r_nom|| [m]")
        ax.set_xlabel("t [s]")
        ax.legend(ncol=len(kinds))
        fig.suptitle(f"{ident['scenario']}: example run, dp = {tuple(ident['example_dp'])} "
                     "(gx, gy, gz [m], m_p [kg])")
        fig.savefig(path)


def plot_deviation(store: CampaignStore, ident: dict, rows, path: Path) -> None:
    """Fig. 6: mean (line) and mean +- std (band) of ||e_r|| over the grid runs still
    flying at each time, per controller."""
    with _figure(figsize=(8, 3.4)) as (plt, fig, ax):
        for kind in ordered(ident["controllers"]):
            if not store.has_series(kind, "nominal"):
                continue
            t = store.series(kind, "nominal")["t"]
            es = [store.series(kind, r["run"])["e"] for r in grid_rows(rows, kind)
                  if store.has_series(kind, r["run"])]
            if not es:
                continue
            mean, std, _ = deviation_over_time(es, len(t))
            c = COLORS.get(kind)
            ax.plot(t, mean, color=c, label=f"{method_name(kind)}: mean over {len(es)} runs")
            ax.fill_between(t, mean - std, mean + std, color=c, alpha=0.2, lw=0,
                            label=f"{method_name(kind)}: mean ± std")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("||e_r|| = ||r - r_nom|| [m]")
        ax.set_title(f"{ident['scenario']}: deviation from the nominal closed loop")
        ax.legend(ncol=2)
        fig.savefig(path)


def plot_success(per_setting: list[tuple[dict, list[dict]]], path: Path, title: str) -> None:
    """Success rates (P_ie, P_nie, P_nie,nbs, total) per controller and setting, grouped
    bars, each labelled with successes / runs and the rate."""
    subsets = (("success_ie", "n_ie", "P_ie (inside E_p)"),
               ("success_nie", "n_nie", "P_nie (outside E_p)"),
               ("success_nie_nbs", "n_nie_nbs", "P_nie,nbs"),
               ("success_total", "runs", "all grid points"))
    # a subset no setting has points in (P_nie of `--grid inside:M`) gets no panel
    subsets = tuple(sub for sub in subsets
                    if any(np.isfinite(r[sub[0]]) for _, recs in per_setting for r in recs))
    labels = [f"N={s['N']}\nQ_v={s['Q_v']:g}" for s, _ in per_setting]
    methods = []
    for _, recs in per_setting:
        for r in recs:
            if r["method"] not in methods:
                methods.append(r["method"])
    width = 0.8 / max(1, len(methods))
    inv = {method_name(k): k for k in COLORS}
    bars_per_panel = len(per_setting) * len(methods)
    ncols = len(subsets) if bars_per_panel <= 8 else 2
    nrows = -(-len(subsets) // ncols)
    panel_w = max(3.2, 0.42 * bars_per_panel + 1.0)
    vertical = bars_per_panel > 8                     # labels upright would overlap
    with _figure(nrows, ncols, figsize=(panel_w * ncols, 3.6 * nrows), sharey=True,
                 squeeze=False, layout="constrained") as (plt, fig, axes):
        for ax in axes.ravel()[len(subsets):]:
            ax.remove()
        for ax, (key, n_key, name) in zip(axes.ravel(), subsets, strict=False):
            for m_i, m in enumerate(methods):
                vals, notes = [], []
                for _, recs in per_setting:
                    r = next((r for r in recs if r["method"] == m), None)
                    v = r[key] if r is not None else np.nan
                    vals.append(v)
                    n = int(r.get(n_key, 0) or 0) if r is not None else 0
                    sep = " " if vertical else "\n"
                    notes.append(f"{round(v * n / 100)}/{n}{sep}{v:.0f}%" if np.isfinite(v)
                                 and n else "")
                x = np.arange(len(per_setting)) + (m_i - (len(methods) - 1) / 2) * width
                bars = ax.bar(x, vals, width, label=m, color=COLORS.get(inv.get(m, ""), None))
                ax.bar_label(bars, notes, fontsize=6 if vertical else 5.5, padding=2,
                             rotation=90 if vertical else 0)
            ax.set_xticks(np.arange(len(per_setting)), labels)
            ax.set_title(name)
            ax.set_ylim(0, 135 if vertical else 118)
            ax.set_yticks(range(0, 101, 20))
            ax.grid(axis="x", visible=False)
            ax.set_ylabel("success rate [%]")
        fig.legend(*axes[0][0].get_legend_handles_labels(), loc="outside lower center",
                   ncol=len(methods), frameon=False)
        fig.suptitle(f"{title} (bar labels: successes/runs and rate)")
        fig.savefig(path)


def write_plots(out: str | Path, log=print) -> list[Path]:
    """Rewrite the campaign's figures; returns the paths written. Figs. 4-6 need the time
    series (DIR/series/): where they are absent (a campaign copied without them) those
    figures are left as they are and a line says so, rather than drawn empty."""
    store = CampaignStore(out)
    ident = store.load_identity()
    rows = store.rows()
    out = Path(out)
    paths = []
    needs_series = (("fig4_spread.png", "grid", lambda p: plot_spread(store, ident, rows, p)),
                    ("fig5_example.png", "example",
                     lambda p: plot_example(store, ident, p, rows)),
                    ("fig6_deviation.png", "grid",
                     lambda p: plot_deviation(store, ident, rows, p)))
    for name, which, draw in needs_series:
        have = [r for r in rows if (r["run"] == "example") == (which == "example")
                and r["index"] != -1 and store.has_series(r["controller"], r["run"])]
        if not have:
            log(f"campaign: {name} not redrawn: no {which} series in {store.series_dir}")
            continue
        draw(out / name)
        paths.append(out / name)
    if ident["resolved_scenario"]["kind"] == "aperture":
        from flightctl.campaign.tables import aperture_table, settings_of

        settings = settings_of(ident)
        _, _, records = aperture_table(rows, settings)
        plot_success([(settings, records)], out / "success_rates.png",
                     f"{ident['scenario']}: success rates")
        paths.append(out / "success_rates.png")
    return paths
