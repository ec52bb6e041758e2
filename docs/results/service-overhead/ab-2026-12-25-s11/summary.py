"""Table of this session's `ab60.sh` folder (bench_CONF_SIDE_i.json / .txt): per pair and
configuration, base and branch medians and p99s of the service overhead and the
receive-to-send latency, the controller's median, the timer probe's p99, the load (1-minute
average before the run and after its timer probe), then the ratios branch / base
and the medians over the pairs.

    python summary.py runs
"""

import json
import re
import statistics
import sys
from pathlib import Path


def load(path: Path) -> tuple[dict, str]:
    text = path.with_suffix(".txt").read_text()
    loads = re.findall(r"load average: ([\d.]+)", text)
    return json.loads(path.read_text()), "/".join(loads)


def main(d: str) -> None:
    print("| config | pair | side | overhead med / p99 ms | receive-to-send med / p99 ms "
          "| controller med ms | timer probe p99 ms | SCHED_FIFO "
          "| load (1 min) before / after the run |")
    print("|---|---|---|---|---|---|---|---|---|")
    ratios, per = [], {}
    for conf in ("default", "fifo"):
        pairs = sorted({int(p.stem.split("_")[-1]) for p in Path(d).glob(f"bench_{conf}_*.json")})
        for i in pairs:
            row = {}
            for side in ("base", "branch"):
                p = Path(d) / f"bench_{conf}_{side}_{i}.json"
                if not p.exists():
                    continue
                r, load_ = load(p)
                r = r.get("service_overhead", r)
                o, lat, c = r["service_overhead_ms"], r["latency_ms"], r["controller_ms"]
                probe = r["timer_probe"]["sleep"]["p99_ms"]
                fifo = r.get("realtime", {}).get("sched_fifo")
                row[side] = (o, lat)
                per.setdefault((conf, side), []).append(o["median"])
                print(f"| {conf} | {i} | {side} | {o['median']:.3f} / {o['p99']:.3f} "
                      f"| {lat['median']:.3f} / {lat['p99']:.3f} | {c['median']:.2f} "
                      f"| {probe:.2f} | {fifo} | {load_} |")
            if len(row) == 2:
                (ob, lb), (oa, la) = row["base"], row["branch"]
                ratios.append((conf, i, oa["median"] / ob["median"], oa["p99"] / ob["p99"],
                               la["median"] / lb["median"], la["p99"] / lb["p99"]))
    print()
    print("| config | pair | overhead median | overhead p99 | receive-to-send median "
          "| receive-to-send p99 |  (branch / base)")
    print("|---|---|---|---|---|---|")
    for conf, i, *r in ratios:
        print(f"| {conf} | {i} | " + " | ".join(f"{v:.2f}" for v in r) + " |")
    print()
    for (conf, side), v in sorted(per.items()):
        print(f"{conf:8s} {side:7s} overhead medians {', '.join(f'{x:.3f}' for x in v)}; "
              f"median of them {statistics.median(v):.3f}")


if __name__ == "__main__":
    main(sys.argv[1])
