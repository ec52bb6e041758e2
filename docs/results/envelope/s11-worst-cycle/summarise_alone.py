"""Worst cycles "because of infeasibility", from `alone.py` records (two versions, each flight
possibly flown more than once: per cycle the least CPU of the repeats, as
s10-first-cycle/summarise.py).

python summarise_alone.py DIR A B SCEN [SCEN ...]     (DIR/A-SCEN.jsonl[.gz], DIR/B-...)

Per scenario, controller and version, over the flights (max over flights of per-flight
ratios; each ratio against that flight's median cycle CPU):
- infeasible cycles: a soft QP solved or re-solved untightened (as summarise.py);
- `worst / med`: the worst such cycle, CPU (the figure of the earlier sessions);
- `excess / med`: the cycle's ProxQP CPU less the cost of the QP it used solved alone
  (fresh ProxQP from du = 0, `alone.py`): the work spent because of infeasibility
  (failed attempts, soft QPs, and the re-solve's own warm start) against the median;
- `(cycle - alone) / med`: the brief's literal figure (it keeps the preparation and the
  rest of the cycle, which every cycle has: `(cycle - solves) / med` of the median-like
  cycles is given beside it);
- `1 + excess / med`: what the worst cycle would cost against the median if only its
  infeasibility were charged to it (the issue's 1.5x applied to that excess);
- iterations: the worst infeasible cycle's ProxQP iterations and its excess over the
  alone solve's, against the flight's median iterations + 1 (deterministic; a soft
  iteration costs more than a hard one);
- the number of infeasible cycles above 1.5x the median: by their CPU, and by their excess
  (1 + excess / med > 1.5);
- `alone / med` of the re-solved cycles (the untightened QP alone) against the worst
  feasible cycle with no infeasibility (`other / med`): whether (a) is an approach QP's cost.
"""

import gzip
import json
import os
import sys
from collections import defaultdict

import numpy as np

ARRAYS = ("cpu_ms", "solve_ms", "alone_ms", "iterations", "alone_it")


def load(path):
    flights = defaultdict(list)
    if not os.path.exists(path) and os.path.exists(path + ".gz"):
        path += ".gz"
    with (gzip.open(path, "rt") if path.endswith(".gz") else open(path)) as fh:
        for line in fh:
            if line.strip():
                d = json.loads(line)
                flights[(d["kind"], tuple(d["dp"]))].append(d)
    out = {}
    for key, runs in flights.items():
        d = dict(runs[0])
        n = min(len(r["cpu_ms"]) for r in runs)
        for r in runs[1:]:
            m = min(len(r["r"]), len(d["r"]))
            assert np.abs(np.array(r["r"][:m]) - np.array(d["r"][:m])).max() < 1e-6, key
        for k in ARRAYS:
            d[k] = np.min([np.asarray(r[k][:n], float) for r in runs], axis=0)
        d["repeats"] = len(runs)
        out[key] = d
    return out


def stats(d):
    cpu, solve, alone = d["cpu_ms"], d["solve_ms"], d["alone_ms"]
    n = len(cpu)
    soft = np.asarray(d["soft"][:n]) > 0
    rel = np.asarray(d["relaxed"][:n]) > 0
    mark = soft | rel
    med = np.median(cpu)
    excess = solve - alone
    s = dict(med=med, n_mark=int(mark.sum()), ok=d["success"],
             rest=float(np.median(cpu - solve) / med))
    if mark.any():
        idx = np.flatnonzero(mark)
        s["worst"] = float(cpu[idx].max() / med)
        s["excess"] = float(excess[idx].max() / med)
        s["over"] = int(np.sum(excess[idx] > 0.5 * med))   # 1 + excess / med > 1.5
        s["over_raw"] = int(np.sum(cpu[idx] > 1.5 * med))
        s["literal"] = float((cpu - alone)[idx].max() / med)
        k = idx[np.argmax(excess[idx])]
        s["excess_at"] = (int(k), int(d["iterations"][k]), int(d["alone_it"][k]),
                          d["solve_kinds"][k], d["alone_status"][k].split(":hard")[0])
        it, med_it = d["iterations"], np.median(d["iterations"]) + 1
        s["worst_it"] = float(it[idx].max() / med_it)
        s["excess_it"] = float((it - d["alone_it"])[idx].max() / med_it)
        if rel.any():
            s["resolved_alone"] = float(alone[rel].max() / med)
    if (~mark).any():
        s["other"] = float(cpu[~mark].max() / med)
    return s


def main():
    folder, a, b, *scens = sys.argv[1:]
    print("| scenario | controller | version | pass | infeasible cycles | median cycle CPU "
          "[ms] | worst / med | excess / med (cycle, iterations, alone iterations, solves, "
          "alone) | 1 + excess / med | (cycle - alone) / med (rest of a median cycle) | "
          "re-solved: alone / med | worst other cycle / med | iterations: worst / (med + 1), "
          "excess / (med + 1) | infeasible cycles > 1.5x med: raw, by excess |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for scen in scens:
        runs = {v: load(os.path.join(folder, f"{v}-{scen}.jsonl")) for v in (a, b)}
        for kind in dict.fromkeys(k for k, _ in runs[a]):
            keys = [k for k in runs[a] if k[0] == kind and k in runs[b]]
            for v in (a, b):
                st = [stats(runs[v][k]) for k in keys]
                def mx(f, st=st):
                    return max((s[f] for s in st if f in s), default=None)

                fmt = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
                ex = max((s for s in st if "excess" in s), key=lambda s: s["excess"],
                         default=None)
                at = "" if ex is None else " ({}, {}, {}, {}, {})".format(*ex["excess_at"])
                print(f"| {scen} | {kind} | {v} | {sum(s['ok'] for s in st)}/{len(st)} | "
                      f"{sum(s['n_mark'] for s in st)} | "
                      f"{np.median([s['med'] for s in st]):.2f} | {fmt(mx('worst'))} | "
                      f"{fmt(mx('excess'))}{at} | "
                      f"{fmt(None if ex is None else 1 + mx('excess'))} | {fmt(mx('literal'))} "
                      f"({np.median([s['rest'] for s in st]):.2f}) | {fmt(mx('resolved_alone'))} | "
                      f"{fmt(mx('other'))} | {fmt(mx('worst_it'))}, {fmt(mx('excess_it'))} | "
                      f"{sum(s.get('over_raw', 0) for s in st)}, "
                      f"{sum(s.get('over', 0) for s in st)} |")


if __name__ == "__main__":
    main()
