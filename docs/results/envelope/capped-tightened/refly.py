"""Re-fly the costliest infeasible flights of the seventh session's single-run grids
(docs/results/envelope/infeasible-cycles/base.jsonl.gz, the branch point 0cc8074, whose
flights 9c3599e flies), top K per (scenario, controller), N = 25, with several versions
of the code interleaved per group (V1, V2, V3, V1, ... per group of flights), each with
infeasible_cycles.py --repeat R (GC off, least CPU per cycle over R flights); each
flight's states in OUT-states/ (compare_states.py of ../infeasible-cycles).

    python refly.py OUT.jsonl K R SCENARIOS TAG=CODE [TAG=CODE ...]
"""
import collections
import gzip
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.join(HERE, "..", "infeasible-cycles")


def main() -> None:
    out, k, repeat, scenarios = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
    versions = dict(v.split("=", 1) for v in sys.argv[5:])
    with gzip.open(os.path.join(SOURCE, "base.jsonl.gz"), "rt") as fh:
        rows = [json.loads(line) for line in fh]
    groups = collections.defaultdict(list)
    for r in rows:
        if r["tag"] == "base" and r["scenario"] in scenarios.split(","):
            groups[(r["scenario"], r["controller"])].append(r)
    for (scenario, kind), flights in sorted(groups.items(),
                                            key=lambda g: scenarios.split(",").index(g[0][0])):
        hit = sorted((r for r in flights if r["n_infeasible"]),
                     key=lambda r: -r["worst_infeasibility_cost_ratio"])[:k]
        if not hit:
            continue
        points = ",".join(str(r["index"]) for r in sorted(hit, key=lambda r: r["index"]))
        sets = ["--set", "horizon=25"] if scenario == "aperture" else []
        for tag, code in versions.items():
            cmd = [sys.executable, os.path.join(SOURCE, "infeasible_cycles.py"), "--scenario",
                   scenario, "--controllers", kind, "--grid",
                   "3x3x3x3" if scenario.startswith("aperture") else "3x3x1x3",
                   "--points", points, "--repeat", repeat, "--tag", tag, "--out", out,
                   "--save-states", out.removesuffix(".jsonl") + "-states", *sets]
            subprocess.run(cmd, env={**os.environ, "PYTHONPATH": code}, check=True)


if __name__ == "__main__":
    main()
