"""Grid flights of two cycles.py run directories (same settings, same points): successes and
max |r - r_base| per setting x controller.  Usage: python compare_runs.py BASE_DIR OTHER_DIR"""
import json
import os
import sys
from collections import defaultdict

import numpy as np
from model import read

base, other = sys.argv[1], sys.argv[2]
print("| setting | controller | success base / other | max dr (m) | flights |")
print("|---|---|---|---|---|")
for fn in sorted(os.listdir(base)):
    if not fn.endswith(".jsonl") or not os.path.exists(os.path.join(other, fn)):
        continue
    a = {(f["kind"], json.dumps(f["dp"])): f for f in read(os.path.join(base, fn))}
    b = {(f["kind"], json.dumps(f["dp"])): f for f in read(os.path.join(other, fn))}
    out = defaultdict(lambda: [0, 0, 0.0, 0])
    for key, fa in a.items():
        fb = b.get(key)
        if fb is None:
            continue
        e = out[key[0]]
        ra, rb = np.asarray(fa["r"]), np.asarray(fb["r"])
        n = min(len(ra), len(rb))
        e[0] += fa["success"]
        e[1] += fb["success"]
        e[2] = max(e[2], float(np.abs(ra[:n] - rb[:n]).max()))
        e[3] += 1
    for kind, (sa, sb, dr, n) in sorted(out.items()):
        print(f"| {fn[:-6]} | {kind} | {sa} / {sb} | {dr:.2g} | {n} |")
