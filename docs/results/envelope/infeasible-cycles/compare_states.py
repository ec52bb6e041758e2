"""Which flights two versions fly differently: the true states saved by
infeasible_cycles.py --save-states, flight by flight.

    python docs/results/envelope/infeasible-cycles/compare_states.py DIR_A TAG_A DIR_B TAG_B

Prints per (scenario, setting, controller): flights compared, flights whose states differ
by more than 1e-9 (any state, any sample; a flight of another length counts as moved),
the largest difference in position [m], and the flights that moved the most.
"""
import collections
import os
import re
import sys

import numpy as np


def main() -> None:
    dir_a, tag_a, dir_b, tag_b = sys.argv[1:5]
    out = collections.defaultdict(list)
    pattern = re.compile(rf"^(.*)-{re.escape(tag_a)}(-N\d+)?-([a-z-]+)-(\d+)\.npy$")
    for name in sorted(os.listdir(dir_a)):
        m = pattern.match(name)
        if not m:
            continue
        scenario, setting, kind, index = m.groups()
        other = os.path.join(dir_b, f"{scenario}-{tag_b}{setting or ''}-{kind}-{index}.npy")
        if not os.path.exists(other):
            continue
        a, b = np.load(os.path.join(dir_a, name)), np.load(other)
        if a.shape != b.shape:
            diff = np.inf
        else:
            diff = float(np.abs(a[:, :3] - b[:, :3]).max()) if len(a) else 0.0
            if diff <= 1e-9 and np.abs(a - b).max() > 1e-9:
                diff = float(np.abs(a - b).max())
        out[(scenario, (setting or "-")[1:] or "default", kind)].append((diff, int(index)))
    print("| scenario | setting | controller | flights | moved (> 1e-9) | largest position "
          "difference [m] | most moved (grid index: m) |")
    print("|" + " --- |" * 7)
    for key in sorted(out):
        rows = out[key]
        moved = [r for r in rows if r[0] > 1e-9]
        top = ", ".join(f"{i}: {d:.1e}" for d, i in sorted(moved, reverse=True)[:3])
        print(f"| {key[0]} | {key[1]} | {key[2]} | {len(rows)} | {len(moved)} | "
              f"{max(r[0] for r in rows):.1e} | {top} |")


if __name__ == "__main__":
    main()
