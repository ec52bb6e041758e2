"""bench_start.py's lines as a table: per line (tree, spec) the start's cycles 0-4
median / p99 / max over the repeats, the first repeat's cycles 0-4 (the process's first
calls), the 'after' phase median / p99, and the load.

    python summ_bench.py IN.jsonl
"""
import json
import sys

print("| tree | spec | load | cycle 0 | 1 | 2 | 3 | 4 (median / p99 / max ms) "
      "| first repeat, cycles 0-4 | after: median / p99 |")
print("|---|---|---|---|---|---|---|---|---|---|")
for line in open(sys.argv[1]):
    r = json.loads(line)
    tree = "base" if "base" in r["tree"] else "branch"
    load = f"{r['load_before'][0]:.2f}-{r['load_after'][0]:.2f}"
    for spec, row in r.items():
        if not isinstance(row, dict) or "after" not in row:
            continue
        cells = [" / ".join(f"{v:.3f}" for v in c) for c in row["per_cycle_median_p99_max_ms"][:5]]
        first = ", ".join(f"{v:.3f}" for v in row["repeat0_first_samples_ms"][:5])
        after = f"{row['after']['median_ms']:.3f} / {row['after']['p99_ms']:.3f}"
        print(f"| {tree} | {spec} | {load} | " + " | ".join(cells) + f" | {first} | {after} |")
