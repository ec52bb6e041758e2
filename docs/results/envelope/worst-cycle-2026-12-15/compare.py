"""Two `worst_cycle.py` runs side by side (folders holding wc.log and, from
WORST_CYCLE_SAVE, states/): per flight the outcome, the cycles with a soft QP and the
re-solved ones, the CPU ratios and the largest true-state difference between the runs.

  python compare.py BEFORE_DIR AFTER_DIR
"""
import re
import sys

import numpy as np

LINE = re.compile(
    r"aperture (\S+) dp=(\[.*?\]).*success (\w+) ?(\S*); (\d+) cycles, (\d+) with a soft QP "
    r"solve, (\d+) re-solved.*median cycle wall ([\d.]+) ms / cpu ([\d.]+) ms; worst/median "
    r"wall ([\d.na]+) \(soft ([\d.na]+), re-solved ([\d.na]+)\), cpu ([\d.na]+) \(soft "
    r"([\d.na]+), re-solved ([\d.na]+)\)")


def parse(path: str) -> list[tuple]:
    return [m.groups() for m in map(LINE.match, open(path)) if m]


def ratio(text: str) -> float:
    return 0.0 if text == "nan" else float(text)


def main() -> None:
    a, b = sys.argv[1], sys.argv[2]
    worst: dict[str, dict] = {}
    for k, (x, y) in enumerate(zip(parse(f"{a}/wc.log"), parse(f"{b}/wc.log"), strict=True)):
        sa, sb = np.load(f"{a}/states/{x[0]}-{k}.npy"), np.load(f"{b}/states/{y[0]}-{k}.npy")
        n = min(len(sa), len(sb))
        diff = float(np.abs(sa[:n] - sb[:n]).max())
        w = worst.setdefault(x[0], {"any": [0.0, 0.0], "soft": [0.0, 0.0], "ok": [0, 0],
                                    "median": [[], []], "diff": 0.0})
        for side, r in enumerate((x, y)):
            w["any"][side] = max(w["any"][side], ratio(r[12]))
            w["soft"][side] = max(w["soft"][side], ratio(r[13]), ratio(r[14]))
            w["ok"][side] += r[2] == "True"
            w["median"][side].append(float(r[8]))
        w["diff"] = max(w["diff"], diff)
        print(f"{x[0]:10s} {x[1][:28]:28s} ok {x[2]}/{y[2]} soft {x[5]}/{y[5]} relaxed "
              f"{x[6]}/{y[6]} cpu median {x[8]}/{y[8]} ms, worst/median {x[12]}/{y[12]}, "
              f"max state difference {diff:.1e}")
    print("controller: CPU worst cycle / its flight's median, any cycle, before -> after; "
          "cycles with a soft QP or re-solved; successes; median cycle; max state diff")
    for kind, w in worst.items():
        print(f"{kind}: {w['any'][0]:.2f} -> {w['any'][1]:.2f}; {w['soft'][0]:.2f} -> "
              f"{w['soft'][1]:.2f}; ok {w['ok'][0]} -> {w['ok'][1]}; median "
              f"{np.median(w['median'][0]):.2f} -> {np.median(w['median'][1]):.2f} ms; "
              f"{w['diff']:.1e}")


if __name__ == "__main__":
    main()
