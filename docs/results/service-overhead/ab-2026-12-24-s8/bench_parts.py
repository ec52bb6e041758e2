"""(Copy of ../bench_parts.py that runs ./parts_wrap.py, with `sendto.preempted`: the
fraction of cycles (x 1e3 in the "us" columns' units: 1000 = every cycle) whose command's
sendto was preempted.)

The bench's service overhead split into its parts, in wall time (not part of the test
suite; issue 10, section 6).

    python docs/results/service-overhead/bench_parts.py S OUT.json

`flightctl bench --service-overhead S` (EXP_CONFIG=YAML: another service configuration)
with the serve process run through `parts_wrap.py`, which times every part of
`Service.cycle` in wall time. Prints the bench's report, then per part the median and
mean over the controller cycles (after 25 of warm-up), largest first: the top-level
parts of the overhead (those inside the work, outside the controller's own timers), the
nested ones indented, and `rest of cycle` (the overhead no wrapped part covers).
"""

import json
import os
import subprocess
import sys

import numpy as np

from flightctl.service import bench

HERE = os.path.dirname(os.path.abspath(__file__))
_popen = subprocess.Popen

TOP = ("link.poll", "_handle", "tracker.state", "_attitude_ok", "fs.begin_cycle",
       "_phase_cycle", "_with_a_solve_s_share", "fs.after_feedback", "_entered_regulation",
       "_regulate", "fs.command", "output.encode", "_announce_transitions",
       "_announce_phases", "link.send", "fs.sent", "_degraded_mode", "deg.sent",
       "link.send_heartbeat_if_due", "tracker.consumed")
NESTED = ("tracker.on_odometry", "gate.process", "deg.on_message", "deg.odometry_valid",
          "sys.sendto", "sendto.preempted", "sys.recvfrom_into", "pending.sent",
          "feedback_cost.add")
AFTER_WORK = ("stats.add", "sink0.cycle", "_plan_budget", "_watchdog", "_prewarm_in_slack")


def _serve_wrapped(cmd, *a, **k):
    if "serve" in cmd:
        i = cmd.index("-m")
        cmd = cmd[:i] + [os.path.join(HERE, "parts_wrap.py")] + cmd[i + 2:]
    return _popen(cmd, *a, **k)


def main(duration_s: float, out: str) -> dict:
    bench.subprocess.Popen = _serve_wrapped
    os.environ["FLIGHTCTL_EXP_OUT"] = out + ".cycles.json"
    r = bench.service_overhead(duration_s, os.environ.get("EXP_CONFIG"))
    print(bench.format_overhead(r))
    rows = json.load(open(out + ".cycles.json"))[25:]
    parts = {}
    for row in rows:
        row["overhead"] = row["work_ms"] - row["ctrl_ms"]
        # the controller's calls beyond its own timers (argument handling, the wrapper)
        row["ctrl calls beyond their timers"] = (row.get("ctrl.feedback", 0)
                                                 + row.get("ctrl.prepare", 0)
                                                 + row.get("ctrl.initialize", 0)
                                                 - row["ctrl_ms"])
        row["rest of cycle"] = row["overhead"] - row["ctrl calls beyond their timers"] - sum(
            row.get(name, 0.0) for name in TOP)
    names = ("overhead",) + TOP + ("ctrl calls beyond their timers", "rest of cycle")
    for name in names + NESTED + AFTER_WORK:
        v = np.array([row.get(name, 0.0) for row in rows]) * 1e3
        parts[name] = {"median_us": float(np.median(v)), "mean_us": float(v.mean()),
                       "p99_us": float(np.percentile(v, 99))}
    print(f"{len(rows)} cycles; wall us per cycle (median / mean / p99):")
    order = sorted(names[1:], key=lambda n: -parts[n]["mean_us"])
    for name in ("overhead",) + tuple(order) + NESTED + AFTER_WORK:
        p = parts[name]
        tag = ("  (nested)" if name in NESTED else
               "  (after the work)" if name in AFTER_WORK else "")
        print(f"  {name:32s} {p['median_us']:8.1f} {p['mean_us']:8.1f} {p['p99_us']:8.1f}"
              f"{tag}")
    res = {"bench": r, "parts_us": parts, "cycles": len(rows)}
    with open(out, "w") as fh:
        json.dump(res, fh, indent=1, default=float)
    return res


if __name__ == "__main__":
    main(float(sys.argv[1]), sys.argv[2])
