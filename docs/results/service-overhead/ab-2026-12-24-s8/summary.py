"""One table of the quiet A/B sittings' bench JSONs: python summary.py DIR ... (per run:
controller, overhead, receive and receive-to-send medians / p99s in ms, the timer probe's
lateness, the share of controller cycles whose ODOMETRY was prechecked, the load average
at the run's end (1 min); then per sitting and side the median of the runs' medians)."""
import glob
import json
import statistics
import sys


def row(d):
    s = d["service_overhead_ms"]
    lat = d["latency_ms"]
    probe = d["timer_probe"]["sleep"]
    pre = d.get("odometry_prechecked")
    pre = "-" if pre is None else f"{100 * pre / max(d['cycles'], 1):.0f} %"
    return (f"{d['controller_ms']['median']:.2f} | {s['median']:.3f} / {s['p99']:.3f} | "
            f"{d['receive_ms']['median']:.3f} | {lat['median']:.3f} / {lat['p99']:.3f} | "
            f"{probe['median_ms']:.3f} / {probe['p99_ms']:.3f} | "
            f"{pre} | "
            f"{d['load_average'][0]:.2f}")


print("| sitting | run | controller ms | overhead ms median / p99 | receive ms | "
      "receive-to-send ms median / p99 | timer probe lateness ms median / p99 | "
      "prechecked | load |")
print("|---|---|---|---|---|---|---|---|---|")
medians = {}
for d in sys.argv[1:]:
    files = sorted(glob.glob(f"{d}/bench_*.json"), key=lambda f: (f[-6:], f))
    for f in files:
        r = json.load(open(f))
        name = f.split("/")[-1][6:-5]
        print(f"| {d} | {name} | {row(r)} |")
        medians.setdefault((d, name.split("_")[0]), []).append(
            r["service_overhead_ms"]["median"])
print()
for (d, side), v in medians.items():
    print(f"{d} {side}: overhead median of the runs' medians {statistics.median(v):.3f} ms "
          f"(runs {', '.join(f'{x:.3f}' for x in v)})")
