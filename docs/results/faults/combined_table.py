"""Print one markdown table of several `flightctl faults` sets (their summary.csv).

    python docs/results/faults/combined_table.py docs/results/faults [SET ...]
    python docs/results/faults/combined_table.py docs/results/faults --s4-s5

Each SET is a folder name under the first argument (default: the lockstep sets in the order
of the README); rows are per set and fault kind, as in each summary.md. `--s4-s5`: the
session-5 sets with session 4's landed % beside them.
"""

import csv
import sys
from pathlib import Path

SETS = ("track-A-nominal-s4", "track-A-fig5dp-s4", "track-B-nominal-s4", "track-B-fig5dp-s4",
        "aperture-nominal-s4", "aperture-fig5dp-s4", "aperture51-nominal-s4",
        "aperture51-fig5dp-s4")
"""The sets flown on the final code of the session that made them (suffix -s4: session 4;
the sets without a suffix are the previous session's)."""
SETS_S5 = tuple(n.replace("-s4", "-s5") for n in SETS if not n.startswith("aperture-"))
"""Session 5 (branch s5-failsafe): the aperture at 51 deg only (the built-in one)."""
SUFFIXES = ("-s4", "-s5", "-a596ff1", "-70d2bec", "-c1817ea")


def fmt(v: str) -> str:
    if v in ("", "None"):
        return "-"
    x = float(v)
    return f"{x:.0f}" if abs(x) >= 10 else f"{x:.2f}"


def measured(r: dict) -> str:
    """The reaction, touchdown and tilt cells every table ends with."""
    return (f"{fmt(r['reaction_median_ms'])} / {fmt(r['reaction_max_ms'])} | "
            f"{fmt(r['vertical_median_m_s'])} / {fmt(r['vertical_max_m_s'])} | "
            f"{fmt(r['horizontal_median_m_s'])} / {fmt(r['horizontal_max_m_s'])} | "
            f"{fmt(r['tilt_max_deg'])} |")


def main(root: str, sets) -> None:
    print("| scenario | dp | fault | runs | not judged | landed % | crashed % | reaction "
          "median / max ms | touchdown down median / max m/s | across median / max m/s | "
          "tilt max after fault deg |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in sets:
        path = Path(root) / name / "summary.csv"
        if not path.exists():
            continue
        base = next((name[:-len(x)] for x in SUFFIXES if name.endswith(x)), name)
        scenario, _, dp = base.rpartition("-")
        dp = "Fig. 5 dp" if dp == "fig5dp" else dp
        for r in csv.DictReader(path.open()):
            print(f"| {scenario} | {dp} | {r['fault']} | {r['runs']} | "
                  f"{r.get('not_judged') or 0} | {float(r['landed_pct']):.0f} | "
                  f"{float(r['crashed_pct']):.0f} | " + measured(r))


def compare(root: str) -> None:
    """Session 5's sets, session 4's landed % beside each row."""
    print("| scenario | dp | fault | runs | landed % s4 | landed % s5 | crashed % s5 | "
          "timeout % s5 | reaction median / max ms | touchdown down median / max m/s | "
          "across median / max m/s | tilt max after fault deg |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in SETS_S5:
        path = Path(root) / name / "summary.csv"
        if not path.exists():
            continue
        old_path = Path(root) / name.replace("-s5", "-s4") / "summary.csv"
        old = ({r["fault"]: r for r in csv.DictReader(old_path.open())}
               if old_path.exists() else {})
        scenario, _, dp = name[:-len("-s5")].rpartition("-")
        dp = "Fig. 5 dp" if dp == "fig5dp" else dp
        for r in csv.DictReader(path.open()):
            was = old.get(r["fault"])
            landed_s4 = "-" if was is None else f"{float(was['landed_pct']):.0f}"
            print(f"| {scenario} | {dp} | {r['fault']} | {r['runs']} | {landed_s4} | "
                  f"{float(r['landed_pct']):.0f} | {float(r['crashed_pct']):.0f} | "
                  f"{float(r['timeout_pct']):.0f} | " + measured(r))


if __name__ == "__main__":
    root = sys.argv[1] if len(sys.argv) > 1 else "docs/results/faults"
    if sys.argv[2:] == ["--s4-s5"]:
        compare(root)
    else:
        main(root, sys.argv[2:] or SETS)
