"""Table of infeasible_cycles.py output: per (scenario, setting, controller) and version,
over its flights: flights with a cycle that hit infeasibility, the worst such cycle against
its flight's median (thread CPU), the worst infeasibility cost (median + the cost of the
solves a feasible cycle would not have made) / median, the worst cycle that did not hit
infeasibility, soft QPs, failed hard attempts, re-solves, success.

    python docs/results/envelope/infeasible-cycles/summarise.py base.jsonl.gz v4.jsonl.gz
"""
import collections
import gzip
import json
import sys


def rows(path):
    with (gzip.open(path, "rt") if path.endswith(".gz") else open(path)) as fh:
        return [json.loads(line) for line in fh]


def main() -> None:
    table = collections.defaultdict(dict)
    for path in sys.argv[1:]:
        for r in rows(path):
            version, _, setting = r["tag"].partition("-")
            key = (r["scenario"], setting or "default", r["controller"])
            table[key].setdefault(version, []).append(r)
    versions = []
    for v in table.values():
        versions += [k for k in v if k not in versions]
    print("| scenario | setting | controller | version | flights | with infeasibility | "
          "worst infeasible / median | worst infeasibility cost / median | "
          "worst other / median | soft QPs | failed hard attempts | re-solves | success | "
          "load |")
    print("|" + " --- |" * 14)
    for key in sorted(table):
        for v in versions:
            fl = table[key].get(v)
            if not fl:
                continue
            inf = [r for r in fl if r["n_infeasible"]]
            wi = max((r["worst_infeasible_ratio"] for r in inf), default=None)
            wc = max(r["worst_infeasibility_cost_ratio"] for r in fl)
            wf = max((r["worst_feasible_ratio"] or 0) for r in fl)
            loads = [r["load"] for r in fl]
            print(f"| {key[0]} | {key[1]} | {key[2]} | {v} | {len(fl)} | {len(inf)} | "
                  f"{'-' if wi is None else f'{wi:.2f}'} | {wc:.2f} | {wf:.2f} | "
                  f"{sum(r['n_soft'] for r in fl)} | {sum(r['n_hard_failed'] for r in fl)} | "
                  f"{sum(r['n_resolved'] for r in fl)} | {sum(r['success'] for r in fl)} | "
                  f"{min(loads):.1f}-{max(loads):.1f} |")


if __name__ == "__main__":
    main()
