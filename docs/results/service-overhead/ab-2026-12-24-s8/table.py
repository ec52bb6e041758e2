"""The per-part tables of `bench_parts.py` runs: python table.py DIR ... (median and mean
us per controller cycle, wall time; the means add up to the overhead, the medians do not)."""
import glob
import json
import sys

KEYS = ["overhead", "link.poll", "_handle", "gate.process", "output.encode", "link.send",
        "sys.sendto", "rest of cycle", "ctrl calls beyond their timers", "_phase_cycle",
        "_with_a_solve_s_share", "fs.command", "pending.sent"]
for d in sys.argv[1:]:
    rows = {}
    for f in sorted(glob.glob(f"{d}/parts_*.json"), key=lambda f: (f[-6:], f)):
        rows[f.split("/")[-1].replace(".json", "").replace("parts_", "")] = json.load(open(f))
    loads = ", ".join(f"{n} {r['bench']['load_average'][0]:.2f}" for n, r in rows.items())
    print(f"{d}: median / mean us per controller cycle (wall); load average (1 min) at the "
          f"end of each: {loads}\n")
    print("| part | " + " | ".join(rows) + " |")
    print("|---|" + "---|" * len(rows))
    for k in KEYS:
        print(f"| {k} | " + " | ".join(
            f"{r['parts_us'][k]['median_us']:.0f} / {r['parts_us'][k]['mean_us']:.0f}"
            if k in r["parts_us"] else "-" for r in rows.values()) + " |")
    pre = [r["parts_us"].get("sendto.preempted") for r in rows.values()]
    print("| sendto preempted, % of cycles | " + " | ".join(
        "-" if p is None else f"{p['mean_us'] / 10:.1f}" for p in pre) + " |")
    for name, key in (("controller median ms", "controller_ms"),
                      ("bench: overhead median / p99 ms", "service_overhead_ms"),
                      ("bench: receive-to-send median / p99 ms", "latency_ms")):
        print(f"| {name} | " + " | ".join(
            f"{r['bench'][key]['median']:.3f}" + ("" if key == "controller_ms" else
                                                  f" / {r['bench'][key]['p99']:.3f}")
            for r in rows.values()) + " |")
    print()
