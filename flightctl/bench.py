"""`flightctl bench`: per-phase cycle times of each controller on the same nominal flight.

Every controller flies the scenario in-process `repeat` times; each cycle's phases are
timed by the controller itself (feedback QP; preparation = gains + tubes + linearisation +
QP build + shift). The initialisation cycle is left out. For ST-MPC the paper's KKT-LU
route is timed on the same QPs beside the Riccati route the controller uses.

`cycle_cpu` is the same cycle in CPU time of the controller's thread: on a machine shared
with other jobs the wall time of a cycle also measures them (at a load average of 13 the
wall median was 5x the CPU median), the CPU time only the work. Variants are flown in
turns (one flight of each per repeat), so that all see the same conditions.
"""

from __future__ import annotations

import logging
import platform
import time

import numpy as np

log = logging.getLogger(__name__)

PHASES = ("cycle", "feedback", "preparation", "linearise", "gains", "tubes", "qp_build",
          "estimation")
ESTIMATE_SUFFIX = "+estimate"
# "<kind>/<variant>" in --controllers: the same controller with these settings, in the same
# run: "no-envelope" (the OCP's envelope rows off: the baseline of issue 11's cost figure),
# "own-stage" / "all-stages" (remark3, issue 14: own-stage is the default),
# "input-tube-task-gains" (task tubes from the input tubes' gains, before task_tube_gains),
# "no-lookahead" (aperture rows over the footprint only, before aperture_lookahead_s)
KIND_VARIANTS = {"no-envelope": {"envelope": False}, "own-stage": {"remark3": "own-stage"},
                 "all-stages": {"remark3": "all-stages"},
                 "input-tube-task-gains": {"task_tube_gains": "input-tubes"},
                 "no-lookahead": {"aperture_lookahead_s": 0.0}}


def _stats(values) -> dict:
    a = np.asarray(values, dtype=float)
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
            "samples": int(a.size)}


def run_benchmark(scenario_name: str, kinds: list[str], horizon: int, repeat: int,
                  tube_gains: list[str] | None = None, estimate: bool = False) -> dict:
    """Per-phase times of each controller of `kinds`; with `tube_gains`, the tube
    controllers (st-mpc, st-mpc-lqr and their variants) once per value, as
    `st-mpc/<value>` (`st-mpc/own-stage/<value>`; the paper's route included), in the
    same run; with `estimate`, every variant also with the
    parameter estimator on (`<label>+estimate`, its update as the `estimation` phase)."""
    from flightctl import load_scenario, make_controller
    from flightctl.gains import kkt_lu_gains
    from flightctl.provenance import scenario_settings
    from sitl.closed_loop import fly

    scenario = load_scenario(scenario_name)
    report: dict = {"_meta": {"scenario": scenario_name, "horizon": horizon,
                              "repeat": repeat, "machine": platform.processor()
                              or platform.machine(), "python": platform.python_version(),
                              "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                              "settings": scenario_settings(
                                  scenario, horizon_override=horizon, controllers=kinds,
                                  repeat=repeat, tube_gains=tube_gains,
                                  estimate=estimate)}}
    variants = []
    for kind in kinds:
        if tube_gains and kind.partition("/")[0] in ("st-mpc", "st-mpc-lqr"):
            variants += [(f"{kind}/{tg}", kind, {"tube_gains": tg}) for tg in tube_gains]
        else:
            variants.append((kind, kind, {}))
    if estimate:
        variants = [v for label, kind, o in variants for v in (
            (label, kind, o), (label + ESTIMATE_SUFFIX, kind, {**o, "estimation.enabled": True}))]
    samples = {label: {p: [] for p in PHASES + ("cycle_cpu",)} for label, _, _ in variants}
    kkt_ms: dict[str, list] = {label: [] for label, _, _ in variants}
    for _, (label, kind, overrides) in ((r, v) for r in range(repeat) for v in variants):

        def record(t, x, u, controller, samples=samples[label], kkt_ms=kkt_ms[label],
                   kind=kind):
            tm = controller.times
            samples["cycle"].append(tm.feedback + tm.preparation)
            samples["cycle_cpu"].append(controller.cycle_cpu_ms)
            for phase in PHASES[1:]:
                samples[phase].append(getattr(tm, phase))
            if kind.startswith("st-mpc") and controller.last_gain_problem is not None:
                start = time.perf_counter()
                kkt_lu_gains(*controller.last_gain_problem)
                kkt_ms.append((time.perf_counter() - start) * 1e3)

        base_kind, _, variant = kind.partition("/")
        settings = {**overrides, **KIND_VARIANTS.get(variant, {})}
        controller = _cpu_timed(make_controller(base_kind, scenario, horizon=horizon,
                                                **settings))
        fly(scenario, controller, on_cycle=record)
    for label, _, _ in variants:
        s = samples[label]
        entry = {p: _stats(v) for p, v in s.items()}
        entry["gains_tubes"] = _stats(np.add(s["gains"], s["tubes"]))
        if kkt_ms[label]:
            entry["gains_kkt_lu"] = _stats(kkt_ms[label])
        report[label] = entry
    for label, _, _ in variants:
        # against standard MPC, and "<kind>/no-envelope" against its "<kind>"
        if label.endswith("/no-envelope"):
            continue
        for key, ref in (("ratio_to_mpc", "mpc"), ("ratio_to_no_envelope",
                                                   label.split("/")[0] + "/no-envelope")):
            if ref in report:
                report[label][key] = {
                    f"{stat}{suffix}": report[label][phase][f"{stat}_ms"]
                    / report[ref][phase][f"{stat}_ms"]
                    for phase, suffix in (("cycle", ""), ("cycle_cpu", "_cpu"))
                    for stat in ("median", "p99")}
    return report


def _cpu_timed(controller):
    """The controller with `cycle_cpu_ms`: the thread CPU time of its last feedback and
    preparation (instance wrappers: the controller's own code is unchanged)."""
    feedback, prepare = controller.feedback, controller.prepare
    controller.cycle_cpu_ms = 0.0

    def timed_feedback(x, t):
        start = time.thread_time()
        u = feedback(x, t)
        controller.cycle_cpu_ms = (time.thread_time() - start) * 1e3
        return u

    def timed_prepare():
        start = time.thread_time()
        prepare()
        controller.cycle_cpu_ms += (time.thread_time() - start) * 1e3

    controller.feedback, controller.prepare = timed_feedback, timed_prepare
    return controller


def format_table(report: dict) -> str:
    meta = report["_meta"]
    lines = [f"scenario {meta['scenario']}, N = {meta['horizon']}, {meta['repeat']} flights "
             f"per controller; median / p99 in ms"]
    cols = ["cycle", "cycle_cpu", "feedback", "preparation", "linearise", "gains", "tubes",
            "gains_tubes", "qp_build", "gains_kkt_lu"]
    if any(k.endswith(ESTIMATE_SUFFIX) for k in report):
        cols.append("estimation")
    width = max([11] + [len(k) + 1 for k in report if not k.startswith("_")])
    lines.append(f"{'controller':<{width}}" + "".join(f"{c:>16}" for c in cols)
                 + f"{'/mpc':>12}{'/no-envelope (cpu)':>22}")
    for kind, entry in report.items():
        if kind.startswith("_"):
            continue
        row = f"{kind:<{width}}"
        for c in cols:
            s = entry.get(c)
            row += f"{s['median_ms']:>8.3f}/{s['p99_ms']:<7.3f}" if s else f"{'-':>16}"
        ratio = entry.get("ratio_to_mpc")
        row += f"{ratio['median']:>6.2f}/{ratio['p99']:<5.2f}" if ratio else f"{'':12}"
        ratio = entry.get("ratio_to_no_envelope")
        if ratio:
            row += (f"{ratio['median']:>6.2f}/{ratio['p99']:<5.2f}"
                    f"({ratio['median_cpu']:.2f}/{ratio['p99_cpu']:.2f})")
        lines.append(row)
    return "\n".join(lines)


def timer_probe(rate_hz: float, duration_s: float) -> dict:
    """How late this machine wakes a fixed-rate loop, with no controller work at all: a
    sleeping loop (as the service's) and a busy-waiting one. If even the busy loop misses
    its deadlines, the CPU itself was taken away (a VM's host, SMIs): no code can fix it."""
    period = 1.0 / rate_hz
    log.info("timer probe: a %g Hz loop, sleeping then busy-waiting, %g s each", rate_hz,
             duration_s / 2)
    out = {}
    for mode in ("sleep", "spin"):
        late_ms = []
        deadline = time.monotonic()
        for _ in range(int(duration_s * rate_hz / 2)):
            deadline += period
            if mode == "sleep":
                time.sleep(max(0.0, deadline - time.monotonic()))
            while time.monotonic() < deadline:
                pass
            late_ms.append((time.monotonic() - deadline) * 1e3)
        a = np.asarray(late_ms)
        out[mode] = {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
                     "max_ms": float(a.max()),
                     "over_20pct_period": int(np.count_nonzero(a > 0.2 * period * 1e3)),
                     "samples": int(a.size)}
    return out
