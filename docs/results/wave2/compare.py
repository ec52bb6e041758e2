"""Tables VI and V of docs/results (pre-wave) beside docs/results/wave2 (wave-2 defaults),
from each campaign's summary.csv; folders not flown yet are skipped.
Run from the repository root:  python docs/results/wave2/compare.py"""
import csv
from pathlib import Path

OLD, NEW = Path("docs/results"), Path("docs/results/wave2")


def rows(folder: Path) -> dict:
    f = folder / "summary.csv"
    return {r["method"] if "method" in r else r["Method"]: r
            for r in csv.DictReader(open(f))} if f.exists() else {}


def pct(r: dict, key: str) -> str:
    return f"{float(r[key]):.1f}" if r else "-"


def main() -> None:
    print("| setting | method | P_ie old / new [%] | total old / new [%] | failures new |")
    print("|---|---|---|---|---|")
    for n in (25, 35):
        for qv in ("0.02", "0.05"):
            name = f"aperture-N{n}-Qv{qv}"
            old, new = rows(OLD / name), rows(NEW / name)
            for m, r in new.items():
                o = old.get(m, {})
                print(f"| N {n}, Q_v {qv} | {m} | {pct(o, 'success_ie')} / "
                      f"{pct(r, 'success_ie')} | {pct(o, 'success_total')} / "
                      f"{pct(r, 'success_total')} | {r['failures'].replace(';', ', ')} |")
    print()
    print("| case | method | RMSE dev. old / new [m] | max dev. old / new [m] | nominal RMSE "
          "old / new [m] | failures new |")
    print("|---|---|---|---|---|---|")
    for case in ("track-A", "track-A-estimate", "track-B", "track-A-yaw", "track-B-yaw"):
        old = rows(OLD / case.replace("-estimate", ""))
        new = rows(NEW / case)
        for m, r in new.items():
            o = old.get(m, {})

            def f(r, k):
                return f"{float(r[k]):.4f}" if r else "-"
            print(f"| {case} | {m} | {f(o, 'rmse_deviation_mean')} / "
                  f"{f(r, 'rmse_deviation_mean')} | {f(o, 'max_deviation')} / "
                  f"{f(r, 'max_deviation')} | {f(o, 'nominal_rmse')} / {f(r, 'nominal_rmse')} "
                  f"| {r['failures'] or 0} |")


if __name__ == "__main__":
    main()
