"""Per setting x controller and version: flights (ok), the worst excess / median of a cycle that
met infeasibility (s12's model, `../s12-worst-cycle/model.py`: the issue's figure), the median
of the flights' median modelled cycles (ms) and the modelled p99 cycle / median (worst flight).
Usage: python summary.py CALIB.json NAME=DIR ...   (ONLY_OK=1: successful flights only)"""
import json
import os
import sys
from collections import defaultdict

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "s12-worst-cycle"))
from model import Model, read, tag_of  # noqa: E402

m = Model(json.load(open(sys.argv[1])))
named = [a.split("=", 1) for a in sys.argv[2:]]
res = defaultdict(dict)
for name, d in named:
    for fn in sorted(os.listdir(d)):
        if not fn.endswith(".jsonl"):
            continue
        for f in read(os.path.join(d, fn)):
            if os.environ.get("ONLY_OK") and not f["success"]:
                continue
            r = m.flight(f)
            mod, base, met = r[:, 0], r[:, 1], r[:, 2] > 0
            med = float(np.median(mod))
            e = res[(tag_of(f), f["kind"])].setdefault(
                name, dict(n=0, ok=0, ex=0.0, med=[], p99=0.0))
            e["n"] += 1
            e["ok"] += bool(f["success"])
            e["med"].append(med)
            e["p99"] = max(e["p99"], float(np.percentile(mod, 99)) / med)
            if met.any():
                e["ex"] = max(e["ex"], float(((mod - base)[met]).max()) / med)
names = [n for n, _ in named]
print("| setting | controller | " + " | ".join(
    f"{n}: flights (ok) | {n}: **worst excess / median** | {n}: median cycle ms | {n}: p99 / median"
    for n in names) + " |")
print("|---|---|" + "---|---|---|---|" * len(names))
for key in sorted(res):
    cells = []
    for n in names:
        e = res[key].get(n)
        cells.append(" | | | " if e is None else
                     f"{e['n']} ({e['ok']}) | **{e['ex']:.2f}** | {np.median(e['med']):.2f} | "
                     f"{e['p99']:.2f}")
    print(f"| {key[0]} | {key[1]} | " + " | ".join(cells) + " |")
