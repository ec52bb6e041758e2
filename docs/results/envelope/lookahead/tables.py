"""Markdown tables of this folder's coarse-grid campaigns (summary.csv of each):
Table VI per setting x variant, Table V per track x task_tube_gains.

    python docs/results/envelope/lookahead/tables.py
"""
import csv
from pathlib import Path

HERE = Path(__file__).parent
VARIANTS = (("base", "main"), ("la0.1", "look-ahead 0.1 s"),
            ("final0.1", "final (look-ahead + all-stages task tubes)"),
            ("final0.05", "final with look-ahead 0.05 s"))


def rows(path: Path) -> list[dict]:
    return list(csv.DictReader(open(path))) if path.exists() else []


def table_vi() -> None:
    settings = sorted(p.name for p in (HERE / "coarse").iterdir() if p.is_dir())
    print("| setting | variant | ST-MPC | MPC | zoRO |")
    print("|---|---|---|---|---|")
    for s in settings:
        for folder, label in VARIANTS:
            got = {r["method"]: r for r in rows(HERE / "coarse" / s / folder / "summary.csv")}
            if not got:
                continue
            cell = [f"{float(got[m]['success_total']):.1f} ({float(got[m]['success_ie']):.1f}), "
                    f"{float(got[m]['tp_mean']):.3f}" if m in got else "-"
                    for m in ("ST-MPC", "MPC", "zoRO")]
            print(f"| {s} | {label} | " + " | ".join(cell) + " |")


def table_v() -> None:
    print("| track | task tubes from | RMSE dev. mean [m] | max dev. [m] | nominal RMSE [m] "
          "| failed |")
    print("|---|---|---|---|---|---|")
    for track in ("track-A", "track-B"):
        for folder, label in (("input-tubes", "input tubes' own-stage gains (main)"),
                              ("all-stages", "all-stages gains (default)")):
            for r in rows(HERE / "coarse-tracks" / track / folder / "summary.csv"):
                print(f"| {track} | {label} | {float(r['rmse_deviation_mean']):.5f} | "
                      f"{float(r['max_deviation']):.4f} | {float(r['nominal_rmse']):.5f} | "
                      f"{r['failures']}/{r['runs']} |")


if __name__ == "__main__":
    table_vi()
    print()
    table_v()
