"""Subset table: max deviation per controller for the flown settings against main's flights.

    python compare_subset.py BASE_RUNS.csv SUBSET.jsonl [SUBSET2.jsonl ...]

BASE_RUNS.csv: a campaign's runs.csv (main's flights, e.g. full-s7/track-B-estimate); each
SUBSET.jsonl from run_subset.sh (ab_subset.py lines). Prints, per file and controller, the
largest maximum deviation over the points, where, the mean of the maxima, and per point
which controller is lowest; then ST-MPC minus each other controller per point.
"""
import csv
import json
import sys
from collections import defaultdict

KINDS = ("st-mpc", "st-mpc-lqr", "zoro", "mpc")


def load_base(path, runs):
    out = defaultdict(dict)
    for row in csv.DictReader(open(path)):
        if row["run"] in runs:
            out[row["controller"]][row["run"]] = float(row["max_deviation_m"])
    return out


def load_jsonl(path):
    out = defaultdict(dict)
    for line in open(path):
        d = json.loads(line)
        out[d["kind"]][d["run"]] = d["max_deviation_m"]
    return out


def report(name, table):
    runs = sorted({r for k in table for r in table[k]})
    print(f"\n## {name} ({len(runs)} points)\n")
    print("| controller | largest max [m] | at | mean of maxima [m] | lowest at points |")
    print("|---|---|---|---|---|")
    lowest = defaultdict(int)
    for r in runs:
        vals = {k: table[k][r] for k in KINDS if r in table.get(k, {})}
        if len(vals) == len(KINDS):
            lowest[min(vals, key=vals.get)] += 1
    for k in KINDS:
        t = table.get(k, {})
        if not t:
            continue
        worst = max(t, key=t.get)
        print(f"| {k} | {t[worst]:.4f} | {worst} | {sum(t.values()) / len(t):.4f} | "
              f"{lowest[k]} / {len(runs)} |")
    st = table.get("st-mpc", {})
    for k in KINDS[1:]:
        diffs = sorted(1e3 * (st[r] - table[k][r]) for r in runs
                       if r in st and r in table.get(k, {}))
        if diffs:
            above = sum(d > 0 for d in diffs)
            print(f"- ST-MPC minus {k}: {diffs[0]:+.1f} to {diffs[-1]:+.1f} mm, median "
                  f"{diffs[len(diffs) // 2]:+.1f}, ST-MPC above at {above} / {len(diffs)}")


def main():
    subsets = [load_jsonl(p) for p in sys.argv[2:]]
    runs = {r for s in subsets for k in s for r in s[k]}
    report(f"main (e4c643f flights as in {sys.argv[1]})", load_base(sys.argv[1], runs))
    for path, s in zip(sys.argv[2:], subsets, strict=True):
        report(path, s)


if __name__ == "__main__":
    main()
