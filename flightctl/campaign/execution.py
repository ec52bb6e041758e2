"""Run a campaign: plan the missing runs, execute them on a local process pool or a Dask
cluster, append each result to the store as it arrives, show progress.

Per controller: one nominal run (dp = 0) and, once it has finished (its positions r_nom are
an input of the deviation metrics), one run per grid point plus the example run of Fig. 5.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import queue
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from flightctl import provenance
from flightctl.campaign.grid import inside_ellipsoid, make_points
from flightctl.campaign.store import CampaignStore, identity
from flightctl.campaign.tasks import RunSpec, run_flight

EXAMPLE_DP = (0.02, -0.02, 0.0, 0.05)  # Fig. 5


def plan(controllers, dp_max, grid, example_dp=EXAMPLE_DP):
    """{controller: (nominal spec, [grid and example specs])}; `grid` as `parse_grid`."""
    points = make_points(dp_max, grid)
    inside = inside_ellipsoid(points, dp_max)
    out = {}
    for kind in controllers:
        nominal = RunSpec(kind, "nominal", -1, (0.0, 0.0, 0.0, 0.0), True)
        rest = [RunSpec(kind, f"g{i:04d}", i, tuple(float(v) for v in p), bool(ins))
                for i, (p, ins) in enumerate(zip(points, inside, strict=True))]
        ex = tuple(float(v) for v in example_dp)
        rest.append(RunSpec(kind, "example", -2, ex, bool(inside_ellipsoid([ex], dp_max)[0])))
        out[kind] = (nominal, rest)
    return out


PARENT_CHECK_S = 1.0
"""How often a worker checks that the campaign process that started it is still alive."""


def _die_with_parent() -> None:
    """A worker ends when its campaign process ends, however it ended (kill -9 included):
    the kernel's parent-death signal where there is one (Linux), and a watcher thread that
    sees the parent change (re-parenting to init or a subreaper) everywhere."""
    parent = os.getppid()
    try:
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:                  # died before prctl took effect
        os._exit(1)

    def watch():
        while True:
            time.sleep(PARENT_CHECK_S)
            if os.getppid() != parent:
                os._exit(1)
    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _init_worker() -> None:
    _die_with_parent()
    # Ctrl-C reaches the whole process group: the parent alone handles it (one line, exit
    # 130, finished runs kept); a worker finishes its flight instead of printing a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    import flightctl  # noqa: F401


class LocalPool:
    """A process pool (spawned processes, BLAS single-threaded, long-lived)."""

    def __init__(self, workers: int):
        self.workers = workers
        self.executor = ProcessPoolExecutor(
            workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker)
        self.description = f"local process pool, {workers} workers"

    def submit(self, key: str, fn, *args):
        return self.executor.submit(fn, *args)

    def cores(self) -> int:
        return self.workers

    def close(self, cancel: bool = False) -> None:
        self.executor.shutdown(wait=not cancel, cancel_futures=cancel)


class DaskCluster:
    """Tasks on an existing Dask distributed scheduler (or a Client-like object)."""

    def __init__(self, address):
        from distributed import Client

        self.client = address if hasattr(address, "submit") else Client(address)
        self._own = self.client is not address
        threads = self.client.nthreads()
        self.workers = sum(threads.values())
        self.description = (f"Dask cluster {self.client.scheduler.address}, "
                            f"{len(threads)} workers, {self.workers} threads")

    def submit(self, key: str, fn, *args):
        return self.client.submit(fn, *args, key=key, pure=False)

    def cores(self) -> int:
        return max(1, self.workers)

    def close(self, cancel: bool = False) -> None:
        if self._own:
            self.client.close()


class Progress:
    """A bar with count, rate and ETA on a terminal; plain periodic lines otherwise."""

    def __init__(self, total: int, stream=None, interval_s: float = 30.0, tty=None):
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.interval = interval_s
        self.start = time.monotonic()
        self.last = -math.inf

    def _text(self) -> str:
        el = time.monotonic() - self.start
        rate = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.nan
        eta_s = "--" if math.isnan(eta) else f"{int(eta // 60)}m{int(eta % 60):02d}s"
        return (f"{self.done}/{self.total} runs, {rate:.2f} runs/s, elapsed "
                f"{int(el // 60)}m{int(el % 60):02d}s, ETA {eta_s}"
                + (f", {self.failed} task errors" if self.failed else ""))

    def update(self, n: int = 1, force: bool = False) -> None:
        self.done += n
        now = time.monotonic()
        if self.tty:
            width = 30
            fill = int(width * self.done / max(1, self.total))
            self.stream.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {self._text()}  ")
            if self.done >= self.total:
                self.stream.write("\n")
            self.stream.flush()
        elif force or self.done >= self.total or now - self.last >= self.interval:
            self.last = now
            self.stream.write(f"campaign: {self._text()}\n")
            self.stream.flush()


def code_version() -> dict:
    """Version, commit ("unknown" outside a checkout), dirty flag and library versions, for
    the session record (`sessions.jsonl`)."""
    v = provenance.code_version()
    return {"version": v["version"], "commit": v["commit"] or "unknown",
            "dirty": bool(v["dirty"]), "dependencies": provenance.dependency_versions()}


def run_campaign(scenario, controllers, grid, out, overrides: dict, backend,
                 command: str = "", example_dp=EXAMPLE_DP, progress_stream=None,
                 progress_interval_s: float = 30.0, log=print) -> dict:
    """Run whatever is missing in `out`; return the session record.

    `scenario` already carries the overridden controller settings.
    """
    store = CampaignStore(out)
    dp_max = scenario.controller.param_deviation_max
    store.open(identity(scenario, controllers, grid, overrides, example_dp))
    have = {(r["controller"], r["run"]) for r in store.rows()}
    plans = plan(controllers, dp_max, grid, example_dp)
    pending_nominal, waiting, ready = [], {}, []
    r_nom = {}
    for kind, (nominal, rest) in plans.items():
        missing = [s for s in rest if (kind, s.run) not in have]
        nominal_ok = (kind, "nominal") in have and store.has_series(kind, "nominal")
        if nominal_ok:
            r_nom[kind] = store.series(kind, "nominal")["r"]
            ready += missing
        else:
            pending_nominal.append(nominal)
            waiting[kind] = missing
    total = len(pending_nominal) + len(ready) + sum(len(v) for v in waiting.values())
    version = code_version()
    record = {"command": command, "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
              "backend": backend.description, "cores": backend.cores(),
              "runs_planned": total, **version}
    log(f"campaign {scenario.name} -> {out}: {total} runs to do "
        f"({len(have)} already done) on {backend.description}")
    done_q: queue.Queue = queue.Queue()
    outstanding = {}

    def submit(spec: RunSpec):
        fut = backend.submit(f"{scenario.name}-{spec.controller}-{spec.run}-"
                             f"{time.monotonic_ns()}", run_flight, scenario, spec,
                             None if spec.index == -1 else r_nom[spec.controller])
        outstanding[id(fut)] = (spec, fut)
        fut.add_done_callback(lambda f, s=spec: done_q.put((s, f)))

    progress = Progress(total, progress_stream, progress_interval_s)
    start = time.monotonic()
    errors = 0
    executed = 0
    cpu_s = 0.0
    try:
        for spec in pending_nominal:
            submit(spec)
        for spec in ready:
            submit(spec)
        while outstanding:
            spec, fut = done_q.get()
            outstanding.pop(id(fut), None)
            try:
                result = fut.result()
            except Exception as exc:  # noqa: BLE001  (a task error must not stop the rest)
                errors += 1
                progress.failed += 1
                log(f"campaign: {spec.controller} {spec.run} dp={spec.dp} raised {exc!r}")
                progress.update()
                continue
            store.append(result["row"], result["series"])
            cpu_s += result.get("cpu_s", 0.0)
            executed += 1
            progress.update()
            if spec.index == -1:
                r_nom[spec.controller] = np.asarray(result["series"]["r"])
                for s in waiting.pop(spec.controller, []):
                    submit(s)
    except KeyboardInterrupt:
        backend.close(cancel=True)
        raise KeyboardInterrupt("interrupted; finished runs are kept, re-run the "
                                "command to resume") from None
    wall = time.monotonic() - start
    # cpu_s: the workers' CPU time in the flights; on a shared machine executed / cpu_s is
    # the rate per fully available core (wall-based runs/s/core counts others' load too).
    record.update({"runs_executed": executed, "task_errors": errors, "wall_s": wall,
                   "cpu_s": cpu_s, "runs_per_cpu_s": executed / cpu_s if cpu_s else None,
                   "runs_per_s_per_core": executed / wall / backend.cores() if wall > 0
                   and executed else None})
    store.log_session(record)
    return record
