"""Tables VI and V, full grid, side by side across code versions, from each campaign's
summary.csv (folders not flown yet print '-'):
pre-wave (docs/results/<table>), wave 2 (docs/results/wave2/<table>, frozen 4ff822f:
envelope on, remark3 all-stages, 45 deg), wave 3 (docs/results/wave3/full/<table>, frozen
11709e1: the current defaults, 51 deg on the aperture, remark3 own-stage) and wave 3 with
in-flight estimation (<table>-estimate).
Run from the repository root:  python docs/results/wave3/full/compare.py > .../tables.md"""
import csv
from pathlib import Path

RESULTS = Path("docs/results")
VERSIONS = (("pre-wave", RESULTS, ""), ("wave 2", RESULTS / "wave2", ""),
            ("wave 3", RESULTS / "wave3" / "full", ""),
            ("wave 3 + estimation", RESULTS / "wave3" / "full", "-estimate"))
METHODS = ("MPC", "ST-MPC", "ST-MPC-LQR", "zoRO")


def rows(folder: Path) -> dict:
    f = folder / "summary.csv"
    if not f.exists():
        return {}
    return {r.get("method") or r.get("Method"): r for r in csv.DictReader(open(f))}


def cell(r: dict, key: str, fmt: str) -> str:
    return format(float(r[key]), fmt) if r and r.get(key) not in (None, "") else "-"


def failures(r: dict) -> str:
    return (r.get("failures") or "0").replace(";", ", ") if r else "-"


def table_vi() -> None:
    names = [v[0] for v in VERSIONS]
    print("## Table VI (aperture, full grid 5x5x3x6): P_ie / total success [%]\n")
    print("| setting | method | " + " | ".join(names) + " | failures, wave 3 / + estimation |")
    print("|---|---|" + "---|" * len(names) + "---|")
    for n in (25, 35):
        for qv in ("0.02", "0.05"):
            name = f"aperture-N{n}-Qv{qv}"
            found = [rows(root / (name + suffix)) for _, root, suffix in VERSIONS]
            for m in METHODS:
                if not any(m in t for t in found):
                    continue
                cells = [f"{cell(t.get(m), 'success_ie', '.1f')} / "
                         f"{cell(t.get(m), 'success_total', '.1f')}" for t in found]
                print(f"| N {n}, Q_v {qv} | {m} | " + " | ".join(cells)
                      + f" | {failures(found[2].get(m))} / {failures(found[3].get(m))} |")
    print()


def table_v() -> None:
    names = [v[0] for v in VERSIONS]
    print("## Table V (tracking, full grid 5x5x3x6): RMSE deviation / max deviation [m]\n")
    print("| case | method | " + " | ".join(names) + " | failures, wave 3 / + estimation |")
    print("|---|---|" + "---|" * len(names) + "---|")
    for case in ("track-A", "track-A-yaw", "track-B", "track-B-yaw"):
        found = [rows(root / (case + suffix)) for _, root, suffix in VERSIONS]
        found[1] = found[1] or {}
        est2 = rows(RESULTS / "wave2" / (case + "-estimate"))
        for m in METHODS:
            if not any(m in t for t in found):
                continue
            cells = [f"{cell(t.get(m), 'rmse_deviation_mean', '.4f')} / "
                     f"{cell(t.get(m), 'max_deviation', '.4f')}" for t in found]
            if est2.get(m):  # wave 2 flew track-A with estimation too: shown beside wave 3's
                cells[3] += (f" (wave 2: {cell(est2[m], 'rmse_deviation_mean', '.4f')} / "
                             f"{cell(est2[m], 'max_deviation', '.4f')})")
            print(f"| {case} | {m} | " + " | ".join(cells)
                  + f" | {failures(found[2].get(m))} / {failures(found[3].get(m))} |")
    print()


if __name__ == "__main__":
    table_vi()
    table_v()
