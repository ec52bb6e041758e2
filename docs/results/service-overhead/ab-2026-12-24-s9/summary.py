"""Table of an `ab60.sh` folder: per pair, base and branch medians and p99s of the service
overhead and the receive-to-send latency, the controller's median, the load, and the
ratios branch / base.

    python docs/results/service-overhead/ab-2026-12-24-s9/summary.py DIR [DIR ...]
"""

import json
import re
import sys
from pathlib import Path


def load(path: Path) -> tuple[dict, str]:
    text = path.with_suffix(".txt").read_text()
    loads = re.findall(r"load average: ([\d.]+)", text)
    return json.loads(path.read_text()), "/".join(loads)


def main(dirs: list[str]) -> None:
    print("| sitting | pair | side | overhead med / p99 ms | receive-to-send med / p99 ms "
          "| controller med ms | timer probe p99 ms | load (1 min) before/end/after |")
    print("|---|---|---|---|---|---|---|---|")
    ratios = []
    for d in dirs:
        pairs = sorted({int(p.stem.split("_")[-1]) for p in Path(d).glob("bench_*_*.json")})
        for i in pairs:
            row = {}
            for side in ("base", "branch"):
                p = Path(d) / f"bench_{side}_{i}.json"
                if not p.exists():
                    continue
                r, load_ = load(p)
                r = r.get("service_overhead", r)
                o, lat, c = r["service_overhead_ms"], r["latency_ms"], r["controller_ms"]
                probe = r["timer_probe"]["sleep"]["p99_ms"]
                row[side] = (o, lat)
                print(f"| {Path(d).name} | {i} | {side} | {o['median']:.3f} / {o['p99']:.3f} "
                      f"| {lat['median']:.3f} / {lat['p99']:.3f} | {c['median']:.2f} "
                      f"| {probe:.2f} | {load_} |")
            if len(row) == 2:
                (ob, lb), (oa, la) = row["base"], row["branch"]
                ratios.append((Path(d).name, i, oa["median"] / ob["median"],
                               oa["p99"] / ob["p99"], la["median"] / lb["median"],
                               la["p99"] / lb["p99"]))
    print()
    print("| sitting | pair | overhead median | overhead p99 | receive-to-send median "
          "| receive-to-send p99 |  (branch / base)")
    print("|---|---|---|---|---|---|")
    for name, i, *r in ratios:
        print(f"| {name} | {i} | " + " | ".join(f"{v:.2f}" for v in r) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
