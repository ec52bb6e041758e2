"""Summarise worst_cycle.py output whose lines carry the version first ("base ...", "branch
...") and "# VERSION SCENARIO KIND TIME load average: ..." headers: per scenario, controller
and version, the flights that pass, cycles with a soft QP / re-solved, the median cycle CPU
(median over flights), the worst cycle that needed the soft QP or the re-solve against its
flight's median (max over flights, CPU), the same for any cycle, and the loads.

python summarise_worst_cycle.py data/worst_cycle.txt
"""

import collections
import re
import sys

import numpy as np

LINE = re.compile(
    r"^(\S+) (\S+) (\S+) dp=(\[[^]]*\]).*success (\w+).*?; (\d+) cycles, (\d+) with a soft QP "
    r"solve, (\d+) re-solved untightened.*median cycle wall ([\d.]+) ms / cpu ([\d.]+) ms; "
    r"worst/median wall ([\d.]+) \(soft ([\w.]+), re-solved ([\w.]+)\), cpu ([\d.]+) "
    r"\(soft ([\w.]+), re-solved ([\w.]+)\)")
HEADER = re.compile(r"# (\S+) (\S+) .*load average: ([\d.]+)")


def main() -> None:
    flights, loads = collections.defaultdict(list), collections.defaultdict(list)
    for path in sys.argv[1:]:
        with open(path) as fh:
            for line in fh:
                head = HEADER.match(line)
                if head:
                    loads[(head.group(1), head.group(2))].append(float(head.group(3)))
                    continue
                m = LINE.match(line)
                if not m:
                    continue
                soft, resolved = float(m.group(15)), float(m.group(16))
                worst = max([x for x in (soft, resolved) if x == x], default=np.nan)
                flights[(m.group(2), m.group(3), m.group(1))].append(dict(
                    ok=m.group(5) == "True", soft=int(m.group(7)), rel=int(m.group(8)),
                    med=float(m.group(10)), any=float(m.group(14)), worst=worst))
    print("| scenario | controller | version | pass | soft-QP cycles | re-solved cycles | "
          "median cycle CPU [ms] | worst infeasible cycle / median | worst any cycle / "
          "median | load |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (scen, kind, version), rows in sorted(flights.items()):
        worst = [r["worst"] for r in rows if r["worst"] == r["worst"]]
        load = ",".join(f"{x:.1f}" for x in loads[(version, scen)])
        print(f"| {scen} | {kind} | {version} | {sum(r['ok'] for r in rows)}/{len(rows)} | "
              f"{sum(r['soft'] for r in rows)} | {sum(r['rel'] for r in rows)} | "
              f"{np.median([r['med'] for r in rows]):.2f} | "
              f"{max(worst) if worst else float('nan'):.2f} | "
              f"{max(r['any'] for r in rows):.2f} | {load} |")


if __name__ == "__main__":
    main()
