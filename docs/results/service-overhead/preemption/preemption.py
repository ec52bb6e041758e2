"""Where the controller's time goes inside `flightctl serve` (not part of the test suite).

    python docs/results/service-overhead/preemption/preemption.py S OUT.json

`flightctl bench --service-overhead S` (EXP_CONFIG=YAML: another service configuration,
e.g. fifo.yaml with realtime.sched_fifo_priority) with the serve process run through
`serve_wrap.py`, which times each controller call in wall and thread CPU time and counts the
thread's involuntary context switches (a preemption) during it. Prints the bench's report
and, per call kind, wall and CPU medians / p99 and the fraction of calls preempted; writes
them to OUT.json (the calls to OUT.json.calls.json, the cycle log to OUT.json.calls.json.log).
"""

import json
import os
import subprocess
import sys

import numpy as np

from flightctl.service import bench

HERE = os.path.dirname(os.path.abspath(__file__))
_popen = subprocess.Popen


def _serve_wrapped(cmd, *a, **k):
    if "serve" in cmd:
        i = cmd.index("-m")
        cmd = cmd[:i] + [os.path.join(HERE, "serve_wrap.py")] + cmd[i + 2:]
    return _popen(cmd, *a, **k)


def main(duration_s: float, out: str) -> dict:
    bench.subprocess.Popen = _serve_wrapped
    os.environ["FLIGHTCTL_EXP_OUT"] = out + ".calls.json"
    r = bench.service_overhead(duration_s, os.environ.get("EXP_CONFIG"))
    print(bench.format_overhead(r))
    rows = json.load(open(out + ".calls.json"))
    res = {"bench": r}
    for name in ("feedback", "prepare"):
        sel = [x for x in rows if x[0] == name][5:]
        wall, cpu = np.array([x[2] for x in sel]), np.array([x[3] for x in sel])
        pre = np.array([x[4] for x in sel]) > 0
        res[name] = {"wall_med": np.median(wall), "wall_p99": np.percentile(wall, 99),
                     "cpu_med": np.median(cpu), "cpu_p99": np.percentile(cpu, 99),
                     "frac_preempted": pre.mean(),
                     "wall_med_not_preempted": np.median(wall[~pre]) if (~pre).any() else None,
                     "cpu_med_not_preempted": np.median(cpu[~pre]) if (~pre).any() else None}
        print(name, {k: None if v is None else round(float(v), 3) for k, v in res[name].items()})
    with open(out, "w") as fh:
        json.dump(res, fh, indent=1, default=float)
    return res


if __name__ == "__main__":
    main(float(sys.argv[1]), sys.argv[2])
