"""The issue's whole-cycle metric (issue 11 §3), deterministic: per cycle of a flight recorded
by cycles.py,

    modelled cycle = P + sum over its QP work items of their modelled CPU,

P the flight's preparation and bookkeeping (everything but the items: linearisation, costs,
rows, gains, tubes, condensing; per scenario setting and controller, the median `rest` of the
calibration flights), a ProxQP solve a + b * iterations + c * mu_updates + d * iterations *
ill(slack) (per setting and solver role: hard attempt and retry 'h', soft QP 's'; fitted on
the calibration flights' solves, robust least squares; ill: `_ill`, soft QPs only), a QP load
and a certificate test the calibration's median of its kind. The cycle's cost "because of
infeasibility" (its excess) is the modelled cycle less the modelled cycle that would have
solved its final QP at once: P, its preparation-phase loads,
its routine certificate test, and the final QP solved alone (cycles.py: hard, or row-scaled
where ProxQP declares it infeasible alone too, or soft where it needs a slack).

A cycle "met infeasibility" if it solved a soft QP or a retry, re-solved untightened, or a
certificate proved its QP infeasible. Against its flight's median modelled cycle:
worst such cycle, worst excess. Beside it s11's proxy: iterations against median + 1.

Usage:
  python model.py fit CALIB.jsonl... > calib.json        (repeats merged: least CPU)
  python model.py check calib.json QUIET.jsonl...        (modelled against measured CPU)
  python model.py table calib.json NAME=DIR...           (per setting x controller;
                                                           ONLY_OK=1: successful flights)
"""

import gzip
import json
import os
import sys
from collections import defaultdict

import numpy as np

KINDS = ("mpc", "st-mpc", "st-mpc-lqr", "zoro")
MIN_SOFT = 100   # soft-QP solves a setting's own soft fit needs (N = 35: 38, at load 12)


def tag_of(flight):
    sets = dict(s.split("=", 1) for s in flight.get("sets", []))
    if "horizon" in sets:
        return f"{flight['scenario']}-N{sets['horizon']}-Qv{sets['weights.velocity']}"
    return flight["scenario"]


def read(path):
    op = gzip.open if path.endswith(".gz") else open
    with op(path, "rt") as fh:
        for line in fh:
            if line.strip():
                yield json.loads(line)


def rest(c):
    if "rest" in c:
        return c["rest"]
    return c["prep"] + c["fb"] - sum(i[5] for i in c["items"])


def measured(c):
    return c.get("meas", c["prep"] + c["fb"])


def merged(paths):
    """The flights of several repeats of the same runs (same code, same flights: the same
    items and iterations per cycle, checked), per cycle the least CPU of the repeats (of the
    cycle, of its rest, of each item): a slowdown of the machine during one repeat goes."""
    groups = defaultdict(list)
    for p in paths:
        for f in read(p):
            key = (tag_of(f), f["kind"], json.dumps(f["dp"]),
                   any("scaled" in s or "retry" in s for s in f.get("sets", [])))
            groups[key].append(f)
    out = []
    for key, fs in groups.items():
        f = fs[0]
        sig = [[(i[0], i[1], i[3]) for i in c["items"]] for c in f["cycles"]]
        same = [g for g in fs if [[(i[0], i[1], i[3]) for i in c["items"]]
                                  for c in g["cycles"]] == sig]
        if len(same) < len(fs):
            print(f"# {key}: {len(fs) - len(same)} repeat(s) differ, not merged", file=sys.stderr)
        for k, c in enumerate(f["cycles"]):
            cs = [g["cycles"][k] for g in same]
            c["meas"] = min(x["prep"] + x["fb"] for x in cs)
            c["rest"] = min(rest(x) for x in cs)
            for j, it in enumerate(c["items"]):
                it[5] = min(x["items"][j][5] for x in cs)
        f["repeats"] = len(same)
        out.append(f)
    return out


def _ill(slack):
    """How ill-conditioned a soft QP is, by its largest slack: ProxQP's CPU per iteration of
    the soft QP grows with it (quiet validation flights, ms per iteration p50: slack < 0.01
    0.078, 0.03-0.1 0.20, 0.1-0.3 0.30, > 0.3 0.41), log10(slack / 0.01) clipped to [0, 2.5]."""
    return float(np.clip(np.log10(max(slack, 1e-12) / 0.01), 0.0, 2.5))


def _robust_fit(X, y):
    keep = np.ones(len(y), bool)
    for _ in range(3):
        coef, *_ = np.linalg.lstsq(X[keep], y[keep], rcond=None)
        r = y - X @ coef
        s = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep]))) + 1e-6
        keep = np.abs(r) < 3.0 * s
    return [float(v) for v in coef], int(keep.sum())


def fit(paths):
    P = defaultdict(list)
    solves = defaultdict(list)
    other = defaultdict(list)
    for f in merged(paths):
        tag = tag_of(f)
        P[f"{tag}|{f['kind']}"].extend(rest(c) for c in f["cycles"])
        for c in f["cycles"]:
            for i in c["items"]:
                if i[0] == "q":
                    role = "s" if i[1] == "s" else "h"
                    for key in (f"{tag}|{role}", f"N{tag.split('-N')[-1][:2]}|{role}"
                                if "-N" in tag else f"N25|{role}"):
                        solves[key].append((i[3], i[6], i[3] * _ill(i[7]), i[5]))
                elif i[0] == "l":
                    other[f"{tag}|l{i[1]}{i[3]}"].append(i[5])
                    other[f"l{i[1]}{i[3]}"].append(i[5])
                elif i[0] == "c":
                    other[f"{tag}|c{i[1]}{i[3]}"].append(i[5])
                    other[f"c{i[1]}{i[3]}"].append(i[5])
    out = {"P": {k: float(np.median(v)) for k, v in P.items()}, "solve": {}, "other": {}}
    for k, v in solves.items():
        a = np.array(v, float)
        if len(a) < 12:
            continue
        coef, n = _robust_fit(np.column_stack([np.ones(len(a)), a[:, 0], a[:, 1], a[:, 2]]),
                              a[:, 3])
        out["solve"][k] = dict(coef=coef, n=len(a), kept=n)
    out["other"] = {k: float(np.median(v)) for k, v in other.items() if len(v) >= 3}
    return out


class Model:
    def __init__(self, calib):
        self.c = calib

    def _hard_b(self, tag):
        horizon = tag.split("-N")[-1][:2] if "-N" in tag else "25"
        for key in (f"{tag}|h", f"N{horizon}|h"):
            if key in self.c["solve"]:
                return self.c["solve"][key]["coef"][1]
        raise KeyError(f"{tag}|h")

    def solve_ms(self, tag, role, it, mu, slack=0.0):
        """A soft QP's fit needs MIN_SOFT solves of its setting (or horizon); otherwise the
        N = 25 soft fit, scaled by the setting's hard CPU per iteration against N = 25's."""
        role = "s" if role == "s" else "h"
        horizon = tag.split("-N")[-1][:2] if "-N" in tag else "25"
        scale = 1.0
        keys = [f"{tag}|{role}", f"N{horizon}|{role}"]
        if role == "s":
            keys = [k for k in keys if self.c["solve"].get(k, {}).get("n", 0) >= MIN_SOFT]
            if not keys:
                keys, scale = ["N25|s"], self._hard_b(tag) / self.c["solve"]["N25|h"]["coef"][1]
        for key in keys:
            if key in self.c["solve"]:
                a, b, m, d = self.c["solve"][key]["coef"]
                return scale * (a + b * it + m * mu + (d * it * _ill(slack) if role == "s"
                                                        else 0.0))
        raise KeyError(f"{tag}|{role}")

    def other_ms(self, tag, key):
        return self.c["other"].get(f"{tag}|{key}", self.c["other"].get(key, 0.0))

    def item_ms(self, tag, i):
        if i[0] == "q":
            return self.solve_ms(tag, i[1], i[3], i[6], i[7])
        if i[0] == "l":
            return self.other_ms(tag, f"l{i[1]}{i[3]}")
        return self.other_ms(tag, f"c{i[1]}{i[3]}")

    def flight(self, f, P=None):
        """Per cycle: modelled ms, at-once ms, met infeasibility, iterations, alone its."""
        tag = tag_of(f)
        if P is None:
            P = self.c["P"][f"{tag}|{f['kind']}"]
        rows = []
        for c in f["cycles"]:
            items = c["items"]
            total = P + sum(self.item_ms(tag, i) for i in items)
            first_q = next((k for k, i in enumerate(items) if i[0] == "q"), len(items))
            routine = [i for i in items[:first_q] if i[0] == "c" and i[2] == "t"]
            base = P + sum(self.item_ms(tag, i) for i in items if i[0] == "l" and i[2] == "p")
            base += sum(self.item_ms(tag, i) for i in routine)
            a = c["alone"]
            if a[0] != "n":
                base += self.solve_ms(tag, a[0], a[1], a[4], a[5])
            met = (any(i[0] == "q" and (i[1] in "sr" or i[2] == "u") for i in items)
                   or any(i[0] == "c" and i[3] == 1 for i in items) or c["rel"])
            it = sum(i[3] for i in items if i[0] == "q")
            rows.append((total, base, bool(met), it, a[1] if a[0] != "n" else 0,
                         measured(c)))
        return np.array(rows, float)


def check(calib, paths):
    m = Model(calib)
    print("| flight | cycles | median measured / modelled ms | infeasible cycles | "
          "their measured / modelled ratio to the median: p50 (p10-p90) | "
          "worst measured / modelled |")
    print("|---|---|---|---|---|---|")
    allr = []
    for f in merged(paths):
            r = m.flight(f)
            mod, meas, met = r[:, 0], r[:, 5], r[:, 2] > 0
            opt = "scaled" if any("scaled" in s for s in f.get("sets", [])) else ""
            line = (f"| {tag_of(f)} {f['kind']} {f['dp']} {opt} x{f['repeats']} | {len(r)} | "
                    f"{np.median(meas):.2f} / {np.median(mod):.2f} | {int(met.sum())} |")
            if met.any():
                q = (meas[met] / np.median(meas)) / (mod[met] / np.median(mod))
                allr.extend(q)
                p10, p90 = np.percentile(q, 10), np.percentile(q, 90)
                line += (f" {np.median(q):.2f} ({p10:.2f}-{p90:.2f}) |"
                         f" {meas[met].max() / np.median(meas):.2f} /"
                         f" {mod[met].max() / np.median(mod):.2f} |")
            else:
                line += " | |"
            print(line)
    if allr:
        allr = np.array(allr)
        print(f"\nall infeasible cycles: (measured/median) / (modelled/median) "
              f"p10 {np.percentile(allr, 10):.2f}, p50 {np.median(allr):.2f}, "
              f"p90 {np.percentile(allr, 90):.2f}, n {len(allr)}")


def table(calib, named):
    m = Model(calib)
    res = defaultdict(dict)
    for name, d in named:
        for fn in sorted(os.listdir(d)):
            if not fn.endswith(".jsonl") and not fn.endswith(".jsonl.gz"):
                continue
            for f in read(os.path.join(d, fn)):
                if os.environ.get("ONLY_OK") and not f["success"]:
                    continue
                r = m.flight(f)
                mod, base, met, it, alone = r[:, 0], r[:, 1], r[:, 2] > 0, r[:, 3], r[:, 4]
                med, med_it = np.median(mod), np.median(it) + 1.0
                key = (tag_of(f), f["kind"])
                e = res[key].setdefault(name, dict(worst=0.0, excess=0.0, it=0.0, it_ex=0.0,
                                                   n_met=0, n_over=0, n_ex=0, flights=0,
                                                   ok=0, cycles=0))
                e["flights"] += 1
                e["ok"] += bool(f["success"])
                e["cycles"] += len(r)
                if met.any():
                    e["worst"] = max(e["worst"], float(mod[met].max() / med))
                    ex = (mod - base)[met] / med
                    e["excess"] = max(e["excess"], float(ex.max()))
                    e["it"] = max(e["it"], float(it[met].max() / med_it))
                    e["it_ex"] = max(e["it_ex"], float((it - alone)[met].max() / med_it))
                    e["n_met"] += int(met.sum())
                    e["n_over"] += int((mod[met] / med > 1.5).sum())
                    e["n_ex"] += int((ex > 0.5).sum())
    names = [n for n, _ in named]
    print("| setting | controller | flights (ok) | " + " | ".join(
        f"{n}: infeasible cycles (> 1.5x) | {n}: worst infeasible cycle / median | "
        f"{n}: worst excess / median | {n}: iterations proxy worst (excess) / (med+1)"
        for n in names) + " |")
    print("|---|---|---|" + "---|" * (4 * len(names)))
    for key in sorted(res):
        cells = []
        fl = ""
        for n in names:
            e = res[key].get(n)
            if e is None:
                cells.append(" | | | ")
                continue
            fl += f"{e['flights']} ({e['ok']}) "
            cells.append(f"{e['n_met']} ({e['n_over']}) | {e['worst']:.2f} | {e['excess']:.2f} | "
                         f"{e['it']:.1f} ({e['it_ex']:.1f})")
        print(f"| {key[0]} | {key[1]} | {fl.strip()} | " + " | ".join(cells) + " |")
    return res


def main():
    cmd = sys.argv[1]
    if cmd == "fit":
        print(json.dumps(fit(sys.argv[2:]), indent=1))
    elif cmd == "check":
        check(json.load(open(sys.argv[2])), sys.argv[3:])
    elif cmd == "table":
        table(json.load(open(sys.argv[2])), [a.split("=", 1) for a in sys.argv[3:]])


if __name__ == "__main__":
    main()
