"""Compare cycle_work.py outputs of two versions: python compare.py DIR A B [SCEN ...].

Per scenario and controller: flights that pass, cycles with a soft QP / re-solved, the median
cycle CPU (median over flights), the worst cycle that needed the soft QP or the re-solve
against its flight's median (max over flights; CPU and, deterministic, ProxQP iterations
against the flight's median iterations + 1), the same for any cycle, ProxQP iterations and
solves summed over the infeasible cycles, and max |r_A - r_B| over the flights.
"""

import json
import os
import sys

import numpy as np


def load(path):
    with open(path) as fh:
        return [json.loads(line) for line in fh if line.strip()]


def mx(xs):
    return f"{max(xs):.2f}" if xs else "-"


def stats(rows):
    out = dict(ok=0, n=len(rows), soft=0, rel=0, med=[], inf=[], infit=[], anyr=[], it=0,
               solves=0)
    for d in rows:
        cpu, it = np.array(d["cpu_ms"]), np.array(d["iterations"])
        mark = (np.array(d["soft"]) > 0) | (np.array(d["relaxed"]) > 0)
        med = np.median(cpu)
        out["ok"] += d["success"]
        out["soft"] += int(np.sum(d["soft"]))
        out["rel"] += int(np.sum(d["relaxed"]))
        out["med"].append(med)
        out["anyr"].append(cpu.max() / med)
        if mark.any():
            out["inf"].append(cpu[mark].max() / med)
            out["infit"].append(it[mark].max() / (np.median(it) + 1))
            out["it"] += int(it[mark].sum())
            out["solves"] += int(np.array(d["solves"])[mark].sum())
    return out


def main():
    folder, a, b = sys.argv[1:4]
    scens = sys.argv[4:] or sorted({f.split("-", 1)[1][:-6] for f in os.listdir(folder)
                                    if f.endswith(".jsonl")})
    print("| scenario | controller | version | pass | soft-QP cycles | re-solved cycles | "
          "median cycle CPU [ms] | worst infeasible cycle / median, CPU | same, ProxQP "
          "iterations / (median + 1) | worst any cycle / median, CPU | iterations / solves "
          "in infeasible cycles | max abs(r_A - r_B) [m] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for scen in scens:
        ra, rb = (load(os.path.join(folder, f"{v}-{scen}.jsonl")) for v in (a, b))
        for kind in dict.fromkeys(d["kind"] for d in ra):
            ka = [d for d in ra if d["kind"] == kind]
            kb = [d for d in rb if d["kind"] == kind]
            dr = max((np.abs(np.array(x["r"])[:min(len(x["r"]), len(y["r"]))]
                             - np.array(y["r"])[:min(len(x["r"]), len(y["r"]))]).max()
                      for x, y in zip(ka, kb, strict=True)), default=float("nan"))
            for v, rows in ((a, ka), (b, kb)):
                s = stats(rows)
                print(f"| {scen} | {kind} | {v} | {s['ok']}/{s['n']} | {s['soft']} | {s['rel']} | "
                      f"{np.median(s['med']):.2f} | {mx(s['inf'])} | {mx(s['infit'])} | "
                      f"{mx(s['anyr'])} | {s['it']} / {s['solves']} | "
                      f"{dr:.1e} |" if v == b else
                      f"| {scen} | {kind} | {v} | {s['ok']}/{s['n']} | {s['soft']} | {s['rel']} | "
                      f"{np.median(s['med']):.2f} | {mx(s['inf'])} | {mx(s['infit'])} | "
                      f"{mx(s['anyr'])} | {s['it']} / {s['solves']} | |")


if __name__ == "__main__":
    main()
