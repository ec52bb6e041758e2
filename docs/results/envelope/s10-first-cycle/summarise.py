"""Worst cycles per scenario and controller, two versions, from cycle_work.py records that
may hold each flight more than once (repeated runs): per cycle the least CPU and the least
ProxQP iterations over the repeats (the flights are the same in every repeat, checked; the
iterations nearly: a soft QP now and then takes a few more or fewer, 11 of 320 flights).

python summarise.py DIR A B SCEN [SCEN ...]   (DIR/A-SCEN.jsonl[.gz], DIR/B-SCEN.jsonl[.gz];
e.g. python summarise.py data cpu-base cpu-branch aperture-low aperture dive track-keep-out)

Columns: flights that pass; cycles that hit infeasibility (a soft QP solved or re-solved
untightened) and of them the first of a stretch; median cycle CPU (median over flights);
the worst such cycle / its flight's median, CPU (max over flights) and which it was
(flight index, cycle, ProxQP iterations, first/later, soft/re-solved); the same in ProxQP
iterations / (median + 1); the worst other cycle (no infeasibility) / median; max |r_A - r_B|.
"""

import gzip
import json
import os
import sys
from collections import defaultdict

import numpy as np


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
        for r in runs[1:]:   # the same flight (r to 1e-12), nearly the same iterations
            m = min(len(r["r"]), len(d["r"]))
            assert np.abs(np.array(r["r"][:m]) - np.array(d["r"][:m])).max() < 1e-6, key
        d["cpu_ms"] = np.min([r["cpu_ms"][:n] for r in runs], axis=0)
        d["iterations"] = np.min([r["iterations"][:n] for r in runs], axis=0)
        d["repeats"] = len(runs)
        out[key] = d
    return out


def flight_stats(d):
    cpu, it = np.asarray(d["cpu_ms"]), np.asarray(d["iterations"])[:len(d["cpu_ms"])]
    soft = np.asarray(d["soft"])[:len(cpu)] > 0
    rel = np.asarray(d["relaxed"])[:len(cpu)] > 0
    mark = soft | rel
    first = mark & ~np.r_[False, mark[:-1]]
    med, med_it = np.median(cpu), np.median(it) + 1
    s = dict(med=med, n_mark=int(mark.sum()), n_first=int(first.sum()), ok=d["success"])
    if mark.any():
        k = int(np.flatnonzero(mark)[np.argmax(cpu[mark])])
        s["worst"] = (cpu[k] / med, k, int(it[k]), "first" if first[k] else "later",
                      "re-solved" if rel[k] else "soft")
        s["worst_it"] = it[mark].max() / med_it
    if (~mark).any():
        s["other"] = cpu[~mark].max() / med
    return s


def main():
    folder, a, b, *scens = sys.argv[1:]
    print("| scenario | controller | version | pass | infeasible cycles (first) | median "
          "cycle CPU [ms] | worst infeasible cycle / median, CPU (flight, cycle, iterations, "
          "first?, kind) | same, iterations / (median + 1) | worst other cycle / median | "
          "repeats | max abs(r_A - r_B) [m] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for scen in scens:
        runs = {v: load(os.path.join(folder, f"{v}-{scen}.jsonl")) for v in (a, b)}
        for kind in dict.fromkeys(k for k, _ in runs[a]):
            keys = [k for k in runs[a] if k[0] == kind and k in runs[b]]
            dr = max(np.abs(np.array(runs[a][k]["r"])[:n] - np.array(runs[b][k]["r"])[:n]).max()
                     for k in keys for n in [min(len(runs[a][k]["r"]), len(runs[b][k]["r"]))])
            for v in (a, b):
                st = [flight_stats(runs[v][k]) for k in keys]
                worst = max((s["worst"] + (i,) for i, s in enumerate(st) if "worst" in s),
                            default=None)
                wit = max((s["worst_it"] for s in st if "worst_it" in s), default=None)
                other = max(s.get("other", 0.0) for s in st)
                wtxt = (f"{worst[0]:.2f} ({worst[5]}, {worst[1]}, {worst[2]}, {worst[3]}, "
                        f"{worst[4]})" if worst else "-")
                reps = sorted({runs[v][k]["repeats"] for k in keys})
                print(f"| {scen} | {kind} | {v} | {sum(s['ok'] for s in st)}/{len(st)} | "
                      f"{sum(s['n_mark'] for s in st)} ({sum(s['n_first'] for s in st)}) | "
                      f"{np.median([s['med'] for s in st]):.2f} | {wtxt} | "
                      f"{'-' if wit is None else f'{wit:.1f}'} | {other:.2f} | "
                      f"{','.join(map(str, reps))} | {'' if v == a else f'{dr:.1e}'} |")


if __name__ == "__main__":
    main()
