"""Per point and controller: main's max deviation (a campaign's runs.csv) beside the flown
settings' (run_subset.sh JSON lines), and which controller is lowest.

    python compare_points.py BASE_RUNS.csv A.jsonl [B.jsonl ...]
"""
import csv
import json
import sys
from collections import defaultdict

KINDS = ("st-mpc", "st-mpc-lqr", "zoro", "mpc")
runs_seen = []
tables = []
for path in sys.argv[2:]:
    t = defaultdict(dict)
    for line in open(path):
        d = json.loads(line)
        t[d["run"]][d["kind"]] = d["max_deviation_m"] if d["success"] else float("inf")
        if d["run"] not in runs_seen:
            runs_seen.append(d["run"])
    tables.append((path, t))
base = defaultdict(dict)
for row in csv.DictReader(open(sys.argv[1])):
    if row["run"] in runs_seen:
        base[row["run"]][row["controller"]] = float(row["max_deviation_m"])
tables.insert(0, ("main", base))
print("| point | variant | " + " | ".join(KINDS) + " | lowest |")
print("|---" * (len(KINDS) + 3) + "|")
for run in runs_seen:
    for name, t in tables:
        vals = t.get(run, {})
        if not vals:
            continue
        low = min(vals, key=vals.get)
        print(f"| {run} | {name} | " + " | ".join(
            f"{vals[k]:.4f}" if k in vals else "-" for k in KINDS) + f" | {low} |")
