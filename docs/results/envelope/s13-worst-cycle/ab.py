"""Measured CPU per cycle, A/B interleaved in one process (the same flights, A B A B ...; per
cycle the least CPU of the repeats, as s12's model.py merges repeats): s12's cycles.py records
each cycle's preparation + feedback CPU (time.process_time) and its QP items.
Per flight and version: the median cycle (ms), the p99 / median, the worst cycle that met
infeasibility / median, all measured; `uptime` before each flight.
Usage: python ab.py REPEATS 'SCEN KIND DP' ... -- A_SETS -- B_SETS  (DP: g,g,g,m or nominal)
Output: one JSON line per flight and version (stdout), the table on stderr at the end."""
import json
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "s12-worst-cycle"))
import cycles  # noqa: E402  (wraps the solver for the per-item records)

import flightctl  # noqa: E402
from flightctl.campaign.command import parse_sets  # noqa: E402

args = sys.argv[1:]
repeats = int(args.pop(0))
cut = args.index("--")
flights = [a.split() for a in args[:cut]]
rest = args[cut + 1:]
cut2 = rest.index("--")
versions = {"A": parse_sets(rest[:cut2]), "B": parse_sets(rest[cut2 + 1:])}
rows = []
for scen, kind, dp in flights:
    sc = flightctl.load_scenario(scen)
    dpv = None if dp == "nominal" else [float(v) for v in dp.split(",")]
    got = {"A": [], "B": []}
    for r in range(repeats):
        for name in ("A", "B"):
            load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
            out = cycles.measure(sc, kind, dpv, versions[name])
            got[name].append(out)
            print(json.dumps(dict(scenario=scen, kind=kind, dp=dp, version=name, repeat=r,
                                  load=load, success=out["success"],
                                  cycles=[[c["prep"] + c["fb"], c["rel"], len(c["items"]),
                                           any(i[0] == "q" and (i[1] in "sr" or i[2] == "u")
                                               for i in c["items"])
                                           or any(i[0] == "c" and i[3] == 1 for i in c["items"])]
                                          for c in out["cycles"]])), flush=True)
    for name in ("A", "B"):
        fs = got[name]
        n = min(len(f["cycles"]) for f in fs)
        meas = np.array([[f["cycles"][k]["prep"] + f["cycles"][k]["fb"] for k in range(n)]
                         for f in fs]).min(axis=0)
        c0 = fs[0]["cycles"]
        met = np.array([bool(c0[k]["rel"]) or any(
            i[0] == "q" and (i[1] in "sr" or i[2] == "u") for i in c0[k]["items"])
            or any(i[0] == "c" and i[3] == 1 for i in c0[k]["items"]) for k in range(n)])
        med = float(np.median(meas))
        rows.append((scen, kind, dp, name, fs[0]["success"], med,
                     float(np.percentile(meas, 99)) / med,
                     float(meas[met].max()) / med if met.any() else 0.0))
print("| flight | version | ok | median cycle ms (measured) | p99 / median | worst infeasible "
      "cycle / median |", file=sys.stderr)
print("|---|---|---|---|---|---|", file=sys.stderr)
for r in rows:
    print(f"| {r[0]} {r[1]} {r[2]} | {r[3]} | {int(r[4])} | {r[5]:.2f} | {r[6]:.2f} | "
          f"{r[7]:.2f} |", file=sys.stderr)
