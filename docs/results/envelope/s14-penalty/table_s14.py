"""Per controller and version, over the flights of cycles_s14.py records: flights (ok),
cycles whose final QP kept a slack above SLACK_TOL, cycles that dropped their tubes (the
untightened re-solve), escalated re-solves (ended with zero slack), s12's whole-cycle model
(`../s12-worst-cycle/model.py`, its quiet calibration): the worst excess / median of a
cycle that met infeasibility (issue 11 §3's figure, worst flight), the worst such cycle /
median, the median of the flights' median cycles; the plant: least min height (m), total
envelope-violation samples, failure reasons.
Usage: python table_s14.py CALIB.json NAME=FILE.jsonl ..."""
import json
import os
import sys
from collections import Counter, defaultdict

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "s12-worst-cycle"))
from model import Model, read  # noqa: E402

m = Model(json.load(open(sys.argv[1])))
res = defaultdict(dict)
for name, path in (a.split("=", 1) for a in sys.argv[2:]):
    for f in read(path):
        r = m.flight(f)
        mod, base, met = r[:, 0], r[:, 1], r[:, 2] > 0
        med = float(np.median(mod))
        e = res[f["kind"]].setdefault(name, dict(n=0, ok=0, slack=0, rel=0, esc=0, zero=0,
                                                 ex=0.0, worst=0.0, med=[], h=np.inf,
                                                 viol=0, why=Counter()))
        e["n"] += 1
        e["ok"] += bool(f["success"])
        e["slack"] += sum(c["slack"] > 1e-7 for c in f["cycles"])
        e["rel"] += sum(c["rel"] for c in f["cycles"])
        e["esc"] += f.get("escalated_solves", 0)
        e["zero"] += f.get("escalated_to_zero", 0)
        e["med"].append(med)
        if met.any():
            e["ex"] = max(e["ex"], float((mod - base)[met].max()) / med)
            e["worst"] = max(e["worst"], float(mod[met].max()) / med)
        env = f.get("envelope", {})
        e["h"] = min(e["h"], env.get("min_height_m", np.inf))
        v = env.get("envelope_violations", {})
        e["viol"] += sum(v.values()) if isinstance(v, dict) else int(v or 0)
        if f["reason"]:
            e["why"][f["reason"].split(" ")[0].split(":")[0]] += 1
print("| controller | version | flights (ok) | slack cycles | tubes dropped | escalated "
      "(to zero) | **worst excess / median** | worst met cycle / median | median cycle ms "
      "| min height m | violation samples | failures |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|")
for kind in sorted(res):
    for name, e in res[kind].items():
        why = ", ".join(f"{k} {n}" for k, n in sorted(e["why"].items())) or "-"
        print(f"| {kind} | {name} | {e['n']} ({e['ok']}) | {e['slack']} | {e['rel']} | "
              f"{e['esc']} ({e['zero']}) | **{e['ex']:.2f}** | {e['worst']:.2f} | "
              f"{np.median(e['med']):.2f} | {e['h']:.3f} | {e['viol']} | {why} |")
