"""The per-part table of `bench_parts.py` runs (mean us per controller cycle; the means add
up, the medians do not): python table.py DIR ..."""
import glob
import json
import sys

KEYS = ["overhead", "link.poll", "_handle", "gate.process", "output.encode", "link.send",
        "sys.sendto", "_degraded_mode", "deg.sent", "rest of cycle",
        "ctrl calls beyond their timers", "_phase_cycle", "_with_a_solve_s_share",
        "fs.command"]
for d in sys.argv[1:]:
    rows = {}
    for side in ("base", "branch"):
        for f in sorted(glob.glob(f"{d}/*{side}_*.json")):
            rows[f.split("/")[-1].replace(".json", "").replace("parts_", "")] = json.load(open(f))
    loads = ", ".join(f"{n} {r['bench']['load_average'][0]:.2f}" for n, r in rows.items())
    print(f"{d}: mean us per controller cycle (wall); load average (1 min) at the end of "
          f"each: {loads}")
    print("| part | " + " | ".join(rows) + " |")
    print("|---|" + "---|" * len(rows))
    for k in KEYS:
        print(f"| {k} | " + " | ".join(f"{r['parts_us'][k]['mean_us']:.0f}"
                                       if k in r["parts_us"] else "-" for r in rows.values())
              + " |")
    print("| bench: overhead median / p99 ms | " + " | ".join(
        f"{r['bench']['service_overhead_ms']['median']:.3f} / "
        f"{r['bench']['service_overhead_ms']['p99']:.3f}" for r in rows.values()) + " |")
    print("| bench: receive-to-send median / p99 ms | " + " | ".join(
        f"{r['bench']['latency_ms']['median']:.3f} / {r['bench']['latency_ms']['p99']:.3f}"
        for r in rows.values()) + " |")
    print()
