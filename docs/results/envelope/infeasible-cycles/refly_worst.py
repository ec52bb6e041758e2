"""Re-fly, for every (scenario, setting, controller), the flights whose worst cycle that hit
infeasibility was costliest in the single-run grids of any version (top K per version,
their union), each version in turn (A, B, A, B per group: interleaved in time), with
infeasible_cycles.py --repeat R (GC off, least CPU per cycle over R flights).

    python refly_worst.py GRID_DIR OUT.jsonl TAG_A=CODE_A TAG_B=CODE_B [K] [R] [SCENARIOS]

Tags in OUT: TAG_AR, TAG_BR (-N35 for N = 35).
"""
import collections
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def main() -> None:
    grid, out = sys.argv[1], sys.argv[2]
    versions = dict(v.split("=", 1) for v in sys.argv[3:5])
    k = int(sys.argv[5]) if len(sys.argv) > 5 else 3
    repeat = sys.argv[6] if len(sys.argv) > 6 else "3"
    only = sys.argv[7].split(",") if len(sys.argv) > 7 else None
    worst = collections.defaultdict(set)
    for tag in versions:
        with open(os.path.join(grid, f"{tag}.jsonl")) as fh:
            rows = [json.loads(line) for line in fh]
        groups = collections.defaultdict(list)
        for r in rows:
            setting = r["tag"].partition("-")[2]
            groups[(r["scenario"], setting, r["controller"])].append(r)
        for key, flights in groups.items():
            if only is not None and key[0] not in only:
                continue
            hit = [r for r in flights if r["n_infeasible"]]
            hit.sort(key=lambda r: -r["worst_infeasibility_cost_ratio"])
            worst[key] |= {r["index"] for r in hit[:k]}
    for (scenario, setting, kind), points in sorted(worst.items()):
        sets = ["--set", "horizon=35"] if setting == "N35" else []
        for tag, code in versions.items():
            cmd = [sys.executable, os.path.join(HERE, "infeasible_cycles.py"), "--scenario",
                   scenario, "--controllers", kind, "--grid",
                   "3x3x3x3" if scenario.startswith("aperture") else "3x3x1x3",
                   "--points", ",".join(map(str, sorted(points))), "--repeat", repeat,
                   "--tag", f"{tag}R" + (f"-{setting}" if setting else ""), "--out", out,
                   *sets]
            subprocess.run(cmd, env={**os.environ, "PYTHONPATH": code}, check=True)


if __name__ == "__main__":
    main()
