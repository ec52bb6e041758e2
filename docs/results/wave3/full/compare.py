"""Tables VI and V, full grid (5x5x3x6), side by side across code versions, from each
campaign's summary.csv (what is not flown yet prints '-'). Versions:
- pre-wave: docs/results/<table> (no envelope);
- wave 2: docs/results/wave2/<table> (frozen 4ff822f: envelope on, 45 deg, all-stages);
- wave 3, 11709e1: docs/results/wave3/full/<table> (frozen 11709e1: 51 deg on the
  aperture, remark3 own-stage; Table VI only, and Table V's MPC, ST-MPC-LQR, zoRO rows,
  which the sixth session's changes do not move);
- wave 3, sixth session: docs/results/wave3/full-s6/<table> (frozen e79260e: aperture
  look-ahead 0.1 s, task_tube_gains all-stages, initial_tube_iterations 2), falling back to
  wave3/full for the rows it did not re-fly because they did not move;
- wave 3, seventh session: docs/results/wave3/full-s7/<table> (frozen 0cc8074: the sixth
  session's defaults; what it did not fly: Table VI at N = 35 and with estimation, Table V's
  other tracks), read first where it has the table; the eighth session flew the rest of its
  queue from the same checkout (run_full_s8.sh), Table VI at N = 35 with estimation in two
  folders per setting: <table>-estimate-st-mpc (flown first: it decides issue 13) and
  <table>-estimate-others.
- wave 3, tenth-eleventh sessions: docs/results/wave3/full-s10/<table> (frozen 3f21d87,
  whose default flights are main's 6abea55): track-B-yaw with estimation;
- wave 3, twelfth session: docs/results/wave3/full-s12/<table> (frozen e4c643f, the same
  default flights): track-B-yaw without estimation.
<table>-estimate: the same with in-flight estimation (issue 13).
Run from the repository root:  python docs/results/wave3/full/compare.py"""
import csv
from pathlib import Path

RESULTS = Path("docs/results")
FULL, S6, S7, S10, S12 = (RESULTS / "wave3" / name
                           for name in ("full", "full-s6", "full-s7", "full-s10", "full-s12"))
METHODS = ("MPC", "ST-MPC", "ST-MPC-LQR", "zoRO")
APERTURE = tuple(f"aperture-N{n}-Qv{q}" for n in (25, 35) for q in ("0.02", "0.05"))
TRACKS = ("track-A", "track-A-yaw", "track-B", "track-B-yaw")


def rows(folder: Path) -> dict:
    f = folder / "summary.csv"
    if not f.exists():
        return {}
    return {r.get("method") or r.get("Method"): r for r in csv.DictReader(open(f))}


def first(folders, method) -> dict:
    """The method's row from the first of `folders` that has it."""
    return next((t[method] for t in map(rows, folders) if method in t), {})


def cell(r: dict, key: str, fmt: str) -> str:
    return format(float(r[key]), fmt) if r and r.get(key) not in (None, "") else "-"


def failures(r: dict) -> str:
    return (r.get("failures") or "0").replace(";", ", ") if r else "-"


def header(title: str, columns) -> None:
    print(f"## {title}\n")
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))


def table_vi() -> None:
    versions = (("pre-wave", lambda n: [RESULTS / n]),
                ("wave 2 (45 deg)", lambda n: [RESULTS / "wave2" / n]),
                ("wave 3, 11709e1", lambda n: [FULL / n]),
                ("wave 3, sixth session's defaults", lambda n: [S7 / n, S6 / n]),
                ("+ estimation", lambda n: [S7 / f"{n}-estimate{part}"
                                            for part in ("", "-st-mpc", "-others")]))
    header("Table VI (aperture): P_ie / total success [%]",
           ["setting", "method", *(v for v, _ in versions),
            "t_p mean [s], sixth session's defaults / + estimation",
            "failures, sixth session's defaults / + estimation"])
    for name in APERTURE:
        for m in METHODS:
            found = [first(where(name), m) for _, where in versions]
            if not any(found):
                continue
            cells = [f"{cell(r, 'success_ie', '.1f')} / {cell(r, 'success_total', '.1f')}"
                     for r in found]
            setting = name.removeprefix("aperture-").replace("-", ", ")
            print(f"| {setting} | {m} | " + " | ".join(cells)
                  + f" | {cell(found[-2], 'tp_mean', '.3f')} / {cell(found[-1], 'tp_mean', '.3f')}"
                  + f" | {failures(found[-2])} / {failures(found[-1])} |")
    print()


def table_v() -> None:
    versions = (("pre-wave", lambda c: [RESULTS / c]),
                ("wave 2", lambda c: [RESULTS / "wave2" / c]),
                ("wave 3, sixth session's defaults", lambda c: [S12 / c, S7 / c, S6 / c, FULL / c]),
                ("wave 3 + estimation",
                 lambda c: [S10 / f"{c}-estimate", S7 / f"{c}-estimate", S6 / f"{c}-estimate",
                            FULL / f"{c}-estimate"]))
    header("Table V (tracking): RMSE deviation / max deviation [m]",
           ["case", "method", *(v for v, _ in versions), "wave 2 + estimation",
            "failures, wave 3 / + estimation"])
    for case in TRACKS:
        for m in METHODS:
            found = [first(where(case), m) for _, where in versions]
            est2 = first([RESULTS / "wave2" / f"{case}-estimate"], m)
            if not any(found):
                continue
            cells = [f"{cell(r, 'rmse_deviation_mean', '.4f')} / "
                     f"{cell(r, 'max_deviation', '.4f')}" for r in found + [est2]]
            print(f"| {case} | {m} | " + " | ".join(cells)
                  + f" | {failures(found[2])} / {failures(found[3])} |")
    print()


if __name__ == "__main__":
    table_vi()
    table_v()
