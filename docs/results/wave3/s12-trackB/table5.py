"""Print the screening table of a screen5*.jsonl: max deviation per point, controller, mode.

    python table5.py screen5.jsonl
"""
import json
import sys
from collections import defaultdict

rows = defaultdict(dict)
for line in open(sys.argv[1]):
    d = json.loads(line)
    mode = d["ov"].get("estimation.first_sample_feedback", "off")
    extra = {k: v for k, v in d["ov"].items()
             if k not in ("estimation.enabled", "estimation.first_sample_feedback")}
    key = (mode + (" " + json.dumps(extra) if extra else ""), d["kind"])
    rows[key][tuple(d["dp"])] = d["max"]
pts = sorted({p for r in rows.values() for p in r}, key=lambda p: -max(
    r.get(p, 0) for r in rows.values()))
print("| mode | controller | " + " | ".join(str(list(p)) for p in pts) + " |")
print("|---" * (len(pts) + 2) + "|")
for (mode, kind), r in rows.items():
    print(f"| {mode} | {kind} | " + " | ".join(f"{r.get(p, float('nan')):.4f}" for p in pts) + " |")
