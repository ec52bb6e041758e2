"""Cost of rerun logging on the loop thread.

    python -m flightctl.viz.bench [--scenario track-A] [--controller st-mpc] [--horizon 25]
                                  [--rate 50] [--out /tmp/bench.rrd]

Flies the scenario in process (`sitl.closed_loop.fly`) without logging and with a
`TubeLogger` (live queue size, file sink): flat out, paced at `--rate` Hz (the callback
sleeps out the rest of the period, as the service's loop does), and paced with the
service's garbage-collector policy (`flightctl.service.rt.GcPolicy`: frozen and disabled
in flight, young generations collected in the slack). Reports, on
the loop thread: the `log_cycle` call (median, p99, max; wall and thread CPU time; in the
runs without logging the same array copies alone, as a control for scheduling noise), and
the controller's feedback
and preparation times with and without the logging thread running beside it (the thread
shares the GIL with the loop).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from flightctl.cli_common import add_json_option, human_stream, write_json
from flightctl.provenance import provenance


def _stats(a) -> dict:
    a = np.asarray(a, dtype=float)
    if not len(a):
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


def run(scenario_name: str, kind: str, horizon: int, rate_hz: float | None,
        out: str | None, queue_size: int, every: int = 1, serve_gc: bool = False) -> dict:
    from flightctl import load_scenario, make_controller
    from flightctl.viz.logger import Frame, TubeLogger
    from sitl.closed_loop import fly

    scenario = load_scenario(scenario_name)
    controller = make_controller(kind, scenario, horizon=horizon)
    logger = None
    if out is not None:
        logger = TubeLogger(scenario, [("save", out)], queue_size=queue_size, every=every)
    call_ms, cpu_ms, fb_ms, prep_ms = [], [], [], []
    period = 1.0 / rate_hz if rate_hz else None
    next_deadline = [None]

    def on_cycle(t, x, u, ctrl):
        fb_ms.append(ctrl.times.feedback)
        prep_ms.append(ctrl.times.preparation)
        t0 = time.perf_counter()
        c0 = time.thread_time()
        if logger is not None:
            logger.log_cycle(t, x, u, ctrl)
        else:                      # control: the same copies, no queue, no thread
            Frame.from_controller(t, x, u, ctrl)
        call_ms.append((time.perf_counter() - t0) * 1e3)
        cpu_ms.append((time.thread_time() - c0) * 1e3)
        if period is not None:
            now = time.perf_counter()
            if next_deadline[0] is None:
                next_deadline[0] = now
            next_deadline[0] += period
            if gc_policy is not None:
                gc_policy.collect_in_slack(next_deadline[0] - time.perf_counter(), period)
            delay = next_deadline[0] - time.perf_counter()
            if delay > 0:
                time.sleep(delay)

    gc_policy = None
    if serve_gc:                   # as `flightctl serve`: gc frozen and off in flight,
        from flightctl.service.rt import GcPolicy  # young generations in the slack

        gc_policy = GcPolicy(True)
        gc_policy.enter_flight()
    try:
        fly(scenario, controller, on_cycle=on_cycle)
    finally:
        if gc_policy is not None:
            gc_policy.release()
    res = {"cycles": len(fb_ms), "rate_hz": rate_hz, "feedback_ms": _stats(fb_ms),
           "preparation_ms": _stats(prep_ms), "call_ms": _stats(call_ms),
           "call_cpu_ms": _stats(cpu_ms)}
    if logger is not None:
        logger.close()
        res.update(dropped=logger.dropped, logged=logger.logged,
                   thread_write_ms=_stats(logger.write_ms))
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m flightctl.viz.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="track-A", help="scenario (default track-A)")
    ap.add_argument("--controller", default="st-mpc", help="controller kind (default st-mpc)")
    ap.add_argument("--horizon", type=int, default=25, help="OCP horizon N (default 25)")
    ap.add_argument("--rate", type=float, default=50.0, help="paced run, Hz")
    ap.add_argument("--queue", type=int, default=64, help="logging queue size, frames")
    ap.add_argument("--every", type=int, default=1, help="log every k-th cycle")
    ap.add_argument("--out", default="/tmp/flightctl-viz-bench.rrd", help="recording file")
    add_json_option(ap, "the timing report (with its provenance)")
    args = ap.parse_args(argv)
    report = {}
    hz = f"{args.rate:g} Hz"
    for label, rate, out, serve_gc in (("no logging, flat out", None, None, False),
                                       ("rerun, flat out", None, args.out, False),
                                       (f"no logging, {hz}", args.rate, None, False),
                                       (f"rerun, {hz}", args.rate, args.out, False),
                                       (f"no logging, {hz}, serve gc", args.rate, None, True),
                                       (f"rerun, {hz}, serve gc", args.rate, args.out, True)):
        report[label] = r = run(args.scenario, args.controller, args.horizon, rate, out,
                                args.queue, args.every, serve_gc)
        line = (f"{label:32s} cycles {r['cycles']:4d}  feedback ms median "
                f"{r['feedback_ms']['median']:.3f} p99 {r['feedback_ms']['p99']:.3f}  "
                f"preparation ms median {r['preparation_ms']['median']:.3f} "
                f"p99 {r['preparation_ms']['p99']:.3f}")
        c, cpu = r["call_ms"], r["call_cpu_ms"]
        what = "log_cycle" if out else "copies only"
        line += (f"\n{'':32s} {what} ms median {c['median']:.4f} p99 {c['p99']:.4f} "
                 f"max {c['max']:.4f} (thread CPU ms median {cpu['median']:.4f} "
                 f"p99 {cpu['p99']:.4f})")
        if out:
            line += (f"; logged {r['logged']}, dropped {r['dropped']}; logging thread "
                     f"ms/frame median {r['thread_write_ms']['median']:.3f}")
        print(line, flush=True, file=human_stream(args))
    if args.json:
        report["provenance"] = provenance(vars(args))
        write_json(args.json, report, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
