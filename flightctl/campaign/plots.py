"""The campaign figures (matplotlib, Agg, PNG): Fig. 4 trajectory spread, Fig. 5 rotor
commands and deviation for the example dp, Fig. 6 deviation mean +- std over time, and the
aperture success rates."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flightctl.campaign.metrics import deviation_over_time, grid_rows
from flightctl.campaign.store import CampaignStore
from flightctl.campaign.tables import method_name, ordered

COLORS = {"st-mpc": "tab:blue", "mpc": "tab:red", "zoro": "tab:green",
          "st-mpc-lqr": "tab:purple"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt




def plot_spread(store: CampaignStore, ident: dict, rows, path: Path) -> None:
    """Fig. 4: every grid trajectory per controller, nominal in black, r_d dashed."""
    plt = _plt()
    kinds = ordered(ident["controllers"])
    aperture = ident["resolved_scenario"]["kind"] == "aperture"
    fig = plt.figure(figsize=(5 * len(kinds), 4.5))
    for j, kind in enumerate(kinds):
        ax = fig.add_subplot(1, len(kinds), j + 1, **({} if aperture else
                                                      {"projection": "3d"}))
        runs = grid_rows(rows, kind)
        alpha = min(0.6, max(0.05, 10.0 / max(1, len(runs))))
        for r in runs:
            if not store.has_series(kind, r["run"]):
                continue
            pos = store.series(kind, r["run"])["r"]
            style = dict(color=COLORS.get(kind, "gray"), alpha=alpha, lw=0.6)
            if aperture:
                ax.plot(pos[:, 0], pos[:, 2], **style)
            else:
                ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], **style)
        if store.has_series(kind, "nominal"):
            s = store.series(kind, "nominal")
            ref = s["rd"]
            if aperture:
                ax.plot(s["r"][:, 0], s["r"][:, 2], "k", lw=1.2, label="nominal")
                ap = ident["resolved_scenario"]["aperture"]
                x0, x1 = ap["x_range"]
                zc, hz = ap["center_z"], ap["half_height"]
                for z0, z1 in ((zc + hz, zc + hz + 0.5), (zc - hz - 0.5, zc - hz)):
                    ax.fill_between([x0, x1], z0, z1, color="0.5", alpha=0.6)
                ax.set_xlabel("x [m]")
                ax.set_ylabel("z [m]")
            else:
                ax.plot(s["r"][:, 0], s["r"][:, 1], s["r"][:, 2], "k", lw=1.2,
                        label="nominal")
                ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=0.8, label="r_d")
                ax.set_xlabel("x [m]")
                ax.set_ylabel("y [m]")
                ax.set_zlabel("z [m]")
        ax.set_title(method_name(kind))
        ax.legend(loc="upper left", fontsize=7)
    fig.suptitle(f"{ident['scenario']}: spread over {len(grid_rows(rows, kinds[0]))} "
                 f"perturbations")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_example(store: CampaignStore, ident: dict, path: Path) -> None:
    """Fig. 5: rotor speeds with limits per controller, and ||e_r|| for the example dp."""
    plt = _plt()
    kinds = [k for k in ordered(ident["controllers"]) if store.has_series(k, "example")]
    if not kinds:
        return
    veh = ident["resolved_scenario"]["vehicle"]
    scale = veh["input_scale_rad2_s2"]
    fig, axes = plt.subplots(len(kinds) + 1, 1, figsize=(8, 2.2 * (len(kinds) + 1)),
                             sharex=True)
    for ax, kind in zip(axes, kinds, strict=False):
        s = store.series(kind, "example")
        omega = np.sqrt(np.maximum(s["u"], 0.0) * scale)
        for i in range(omega.shape[1]):
            ax.plot(s["t"], omega[:, i], lw=0.9, label=f"rotor {i}")
        for lim in (veh["rotor_speed_min_rad_s"], veh["rotor_speed_max_rad_s"]):
            ax.axhline(lim, color="0.6", ls="--", lw=0.8)
        ax.set_ylabel("rad/s")
        ax.set_title(f"{method_name(kind)}: commanded rotor speeds", fontsize=9)
        ax.legend(fontsize=6, ncol=4, loc="lower right")
    ax = axes[-1]
    for kind in kinds:
        s = store.series(kind, "example")
        ax.plot(s["t"][:len(s["e"])], s["e"], color=COLORS.get(kind), label=method_name(kind))
    ax.set_ylabel("||r - r_nom|| [m]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7)
    fig.suptitle(f"{ident['scenario']}, dp = {tuple(ident['example_dp'])}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_deviation(store: CampaignStore, ident: dict, rows, path: Path) -> None:
    """Fig. 6: mean and std (shaded) of ||e_r|| over the grid, per controller."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.5))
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
        ax.plot(t, mean, color=c, label=method_name(kind))
        ax.fill_between(t, mean - std, mean + std, color=c, alpha=0.2)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("||e_r|| [m]")
    ax.set_title(f"{ident['scenario']}: deviation from the nominal closed loop")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_success(per_setting: list[tuple[dict, list[dict]]], path: Path, title: str) -> None:
    """Success rates (P_ie, P_nie, total) per controller and setting, grouped bars."""
    plt = _plt()
    subsets = (("success_ie", "P_ie"), ("success_nie", "P_nie"),
               ("success_nie_nbs", "P_nie,nbs"), ("success_total", "total"))
    # a subset no setting has points in (P_nie of `--grid inside:M`) gets no panel
    subsets = tuple((key, name) for key, name in subsets
                    if any(np.isfinite(r[key]) for _, recs in per_setting for r in recs))
    fig, axes = plt.subplots(1, len(subsets), figsize=(4 * len(subsets), 3.8), sharey=True,
                             squeeze=False)
    axes = axes[0]
    labels = [f"N={s['N']}\nQv={s['Q_v']:g}" for s, _ in per_setting]
    methods = []
    for _, recs in per_setting:
        for r in recs:
            if r["method"] not in methods:
                methods.append(r["method"])
    width = 0.8 / max(1, len(methods))
    inv = {method_name(k): k for k in COLORS}
    for ax, (key, name) in zip(axes, subsets, strict=True):
        for m_i, m in enumerate(methods):
            vals = []
            for _, recs in per_setting:
                v = [r[key] for r in recs if r["method"] == m]
                vals.append(v[0] if v else np.nan)
            x = np.arange(len(per_setting)) + (m_i - (len(methods) - 1) / 2) * width
            ax.bar(x, vals, width, label=m, color=COLORS.get(inv.get(m, ""), None))
        ax.set_xticks(np.arange(len(per_setting)), labels, fontsize=8)
        ax.set_title(name)
        ax.set_ylim(0, 105)
    axes[0].set_ylabel("success rate [%]")
    axes[-1].legend(fontsize=7, loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_plots(out: str | Path) -> list[Path]:
    store = CampaignStore(out)
    ident = store.load_identity()
    rows = store.rows()
    out = Path(out)
    paths = []
    plot_spread(store, ident, rows, out / "fig4_spread.png")
    paths.append(out / "fig4_spread.png")
    plot_example(store, ident, out / "fig5_example.png")
    paths.append(out / "fig5_example.png")
    plot_deviation(store, ident, rows, out / "fig6_deviation.png")
    paths.append(out / "fig6_deviation.png")
    if ident["resolved_scenario"]["kind"] == "aperture":
        from flightctl.campaign.tables import aperture_table, settings_of

        settings = settings_of(ident)
        _, _, records = aperture_table(rows, settings)
        plot_success([(settings, records)], out / "success_rates.png",
                     f"{ident['scenario']}: success rates")
        paths.append(out / "success_rates.png")

    return paths
