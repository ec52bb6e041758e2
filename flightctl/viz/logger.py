"""Live logging to rerun off the control loop.

The loop thread calls `TubeLogger.log_cycle(t_s, x, u, controller)` once per cycle, after
the preparation phase. That call only copies the arrays of the cycle into a `Frame` and
appends it to a bounded queue; it never blocks, never calls rerun and never waits for the
logging thread. When the queue is full the frame is dropped and counted (`dropped`).
A daemon thread takes frames off the queue, converts them (tube eigen-decompositions,
quaternions, tightened bounds) and logs them with `flightctl.viz.layout.FrameWriter`.

Sinks (``--rerun`` on the command line, several allowed)::

    spawn            start a local viewer (`rerun` on PATH) and stream to it over gRPC
    connect [URL]    stream to a running viewer; URL default rerun+http://127.0.0.1:9876/proxy
    save FILE.rrd    record to a file
    serve-web [PORT] [BIND]   host the web viewer (default port 9090, gRPC on 9876) for a
                     browser elsewhere, bound to 127.0.0.1 unless BIND says otherwise (0.0.0.0)

`connect` first checks that something listens at the URL: a viewer that does not answer
is left out with a warning, and its frames are not counted as logged.
"""

from __future__ import annotations

import collections
import json
import logging
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
from dataclasses import dataclass

import numpy as np

log = logging.getLogger("flightctl.viz")

DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
DEFAULT_WEB_PORT = 9090
DEFAULT_GRPC_PORT = 9876
PROBE_TIMEOUT_S = 1.0
DEFAULT_QUEUE = 64
FLUSH_TIMEOUT_S = 5.0
"""close(): wait at most this long for the sinks (a viewer that never answers)."""


@dataclass
class Frame:
    """One cycle, as copied on the loop thread (all optional except t_s)."""

    t_s: float
    x: np.ndarray | None = None              # (13,) state estimate, world ENU, q wxyz
    u: np.ndarray | None = None              # (4,) command, model units
    x_pred: np.ndarray | None = None         # (N+1, 13)
    u_pred: np.ndarray | None = None         # (N, 4)
    rho_u: np.ndarray | None = None          # (N, 4)
    position_tube: np.ndarray | None = None  # (N+1, 3, 3)
    status: str | None = None
    qp_iterations: int | None = None
    times: tuple | None = None               # feedback, preparation, gains, tubes ms
    cycle_ms: float | None = None            # the loop's whole cycle, if it measures it
    mode: str | None = None                  # service failsafe mode
    position: np.ndarray | None = None       # (3,) when x is unknown (replay)
    command_rad_s: np.ndarray | None = None  # (4,) when u is unknown (replay)
    rho_u_max: float | None = None           # when rho_u is unknown (replay)
    p_hat: np.ndarray | None = None          # (4,) with an estimator: the prediction's p
    param_halfwidth: np.ndarray | None = None  # (4,) sqrt(W_ii) of the tubes' W
    p_true: np.ndarray | None = None         # (4,) the plant's p, when known (sim)

    @classmethod
    def from_controller(cls, t_s: float, x, u, controller, cycle_ms: float | None = None,
                        mode: str | None = None) -> Frame:
        p = controller.prediction
        tm = controller.times
        if p is None:                            # not prepared yet: the state only
            return cls(float(t_s), np.array(x, dtype=float), np.array(u, dtype=float),
                       cycle_ms=cycle_ms, mode=mode)
        estimated = getattr(controller, "estimator", None) is not None
        return cls(float(t_s), np.array(x, dtype=float), np.array(u, dtype=float),
                   p.x.copy(), p.u.copy(), p.rho_u.copy(),
                   None if controller.kind == "mpc" else p.position_tube.copy(),
                   p.status.value, int(p.qp_iterations),
                   (tm.feedback, tm.preparation, tm.gains, tm.tubes), cycle_ms, mode,
                   p_hat=p.p_hat.copy() if estimated else None,
                   param_halfwidth=(np.sqrt(np.maximum(np.diag(p.param_weight), 0.0))
                                    if estimated else None))

    def to_record(self) -> dict:
        """JSON-ready fields (the optional per-cycle fields `flightctl replay` accepts)."""
        out = {}
        for key in ("x", "u", "x_pred", "u_pred", "rho_u", "position_tube"):
            v = getattr(self, key)
            if v is not None:
                out[key] = np.asarray(v).tolist()
        return out


def _port(text: str, words) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise ValueError(f"--rerun {' '.join(words)}: PORT: expected an integer in "
                         f"[0, 65535], got {text!r}")
    return port


def parse_sinks(specs) -> list[tuple[str, object]]:
    """`--rerun` values (lists of words) to [(kind, arg)]; raises ValueError.

    serve-web's arg is (web port, bind address)."""
    out = []
    for spec in specs or []:
        words = [spec] if isinstance(spec, str) else list(spec)
        kind, rest = words[0], words[1:]
        if kind == "spawn" and not rest:
            out.append(("spawn", None))
        elif kind == "connect" and len(rest) <= 1:
            out.append(("connect", rest[0] if rest else DEFAULT_URL))
        elif kind == "save" and len(rest) == 1:
            out.append(("save", rest[0]))
        elif kind == "serve-web" and len(rest) <= 2:
            port = _port(rest[0], words) if rest else DEFAULT_WEB_PORT
            out.append(("serve-web", (port, rest[1] if len(rest) > 1 else "127.0.0.1")))
        else:
            raise ValueError(f"--rerun {' '.join(words)}: expected 'spawn', 'connect [URL]', "
                             "'save FILE.rrd' or 'serve-web [PORT] [BIND]'")
    return out


def viewer_answers(url: str, timeout_s: float = PROBE_TIMEOUT_S) -> bool:
    """Whether something accepts TCP connections at a rerun gRPC URL's host and port."""
    parsed = urllib.parse.urlsplit(url.replace("rerun+http", "http", 1)
                                   .replace("rerun+https", "https", 1)
                                   .replace("rerun://", "https://", 1))
    host = parsed.hostname or "127.0.0.1"
    port = parsed.port or (443 if parsed.scheme == "https" else DEFAULT_GRPC_PORT)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


class Recording:
    """A rerun RecordingStream with its sinks, and what became of them (`notes`)."""

    def __init__(self, stream, notes: list[str], live_sinks: int, children=()):
        self.stream = stream
        self.notes = notes            # one line per sink left out or opened elsewhere
        self.live_sinks = live_sinks  # sinks that receive the frames
        self.children = list(children)  # web-viewer server processes, ended by close()

    def close(self) -> None:
        """Disconnect the sinks and end the web-viewer servers this recording started."""
        try:
            self.stream.disconnect()
        finally:
            for proc in self.children:
                proc.terminate()
                try:
                    proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    proc.kill()
            self.children = []


def _rerun_cli() -> list[str]:
    """The rerun CLI binary itself. `python -m rerun` runs it as a child of a Python wrapper,
    so terminating that process left the server running (and its ports taken)."""
    try:
        import rerun_cli
    except ImportError:
        return [sys.executable, "-m", "rerun"]
    binary = os.environ.get("RERUN_CLI_PATH") or os.path.join(
        os.path.dirname(rerun_cli.__file__), "rerun" + (".exe" if os.name == "nt" else ""))
    return [binary] if os.path.exists(binary) else [sys.executable, "-m", "rerun"]


def start_web_viewer(web_port: int, bind: str, grpc_port: int = DEFAULT_GRPC_PORT,
                     wait_s: float = 20.0) -> subprocess.Popen:
    """The rerun CLI hosting the web viewer and its gRPC proxy, both bound to `bind`.

    rerun's Python `serve_web_viewer` always listens on all interfaces; the CLI's `--bind`
    covers both servers, so a companion computer exposes nothing unless told to."""
    proc = subprocess.Popen(
        [*_rerun_cli(), "--serve-web", "--bind", bind,
         "--web-viewer-port", str(web_port), "--port", str(grpc_port)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True)
    deadline = time.monotonic() + wait_s
    url = f"rerun+http://{bind if bind not in ('0.0.0.0', '::') else '127.0.0.1'}:{grpc_port}/proxy"
    while not viewer_answers(url, 0.2):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            err = (proc.communicate()[1] or "").strip().splitlines()
            raise ValueError(f"--rerun serve-web {web_port} {bind}: the rerun web server did "
                             f"not start ({err[-1] if err else 'no answer on gRPC port '}"
                             f"{'' if err else grpc_port})")
        time.sleep(0.1)
    return proc


def open_recording(sinks, application_id: str = "flightctl", name: str | None = None,
                   blueprint=None, settings: dict | None = None, *, spawner=None,
                   web_server=None) -> Recording:
    """A `Recording` whose `.stream` (a rerun RecordingStream) writes to every sink of
    `parse_sinks(...)` output.

    `spawner` (default `rerun.spawn`) and `web_server` (default `start_web_viewer`) are
    parameters so that tests can check the calls without a display.
    """
    import rerun as rr

    spawner = spawner or rr.spawn
    web_server = web_server or start_web_viewer
    rec = rr.RecordingStream(application_id, recording_id=name)
    targets: dict = {}                   # duplicate sinks are an error in rerun: keep one
    notes: list[str] = []
    children = []
    for kind, arg in sinks:
        if kind == "spawn":
            if "spawned" not in targets:
                # The recording must be passed: without it rerun checks the (absent) global
                # recording, says "Rerun is disabled - spawn() call ignored" and starts nothing.
                spawner(port=DEFAULT_GRPC_PORT, connect=False, recording=rec)
                targets["spawned"] = None
            targets[("grpc", DEFAULT_URL)] = lambda: rr.GrpcSink(DEFAULT_URL)
        elif kind == "connect":
            if ("grpc", arg) in targets:
                continue
            if not viewer_answers(arg):
                notes.append(f"no viewer answers at {arg} (start `rerun` there first): "
                             "not streaming to it")
                log.warning("rerun: %s", notes[-1])
                continue
            targets[("grpc", arg)] = lambda arg=arg: rr.GrpcSink(arg)
        elif kind == "save":
            targets[("file", arg)] = lambda arg=arg: rr.FileSink(arg)
        elif kind == "serve-web" and not children:
            port, bind = arg
            children.append(web_server(port, bind, DEFAULT_GRPC_PORT))
            host = bind if bind not in ("0.0.0.0", "::") else socket.gethostname()  # noqa: S104
            grpc_url = f"rerun+http://127.0.0.1:{DEFAULT_GRPC_PORT}/proxy"
            targets[("grpc", grpc_url)] = lambda url=grpc_url: rr.GrpcSink(url)
            notes.append(f"web viewer at http://{host}:{port}/?url="
                         f"{urllib.parse.quote(grpc_url, safe='')}")
            log.warning("rerun: %s", notes[-1])
    made = [make() for make in targets.values() if make is not None]
    rec.set_sinks(*made, default_blueprint=blueprint)
    if settings is not None:
        _log_provenance(rec, settings)
    return Recording(rec, notes, len(made), children)


def _log_provenance(rec, settings: dict) -> None:
    """The provenance record as a recording property and a static text entity."""
    import rerun as rr

    from flightctl.provenance import one_line, provenance

    prov = provenance(settings)
    deps = prov["dependencies"]
    rec.send_property("flightctl", rr.AnyValues(
        version=prov["flightctl"]["version"], commit=prov["flightctl"]["commit"] or "",
        dependencies=", ".join(f"{k} {v}" for k, v in deps.items()),
        command=prov["command"]))
    rec.log("provenance", rr.TextDocument(f"{one_line(prov)}\n\n"
                                          + json.dumps(prov, indent=1, default=str)),
            static=True)


class TubeLogger:
    """Bounded queue + logging thread. `log_cycle` is the only loop-side call.

    `sinks` is `parse_sinks` output (or raw `--rerun` values); `recording` an existing
    RecordingStream instead. `queue_size` bounds the frames waiting for the thread: live
    loops keep it small (frames are dropped, not delayed); `sim` makes it hold the whole
    flight since its loop is not real time.
    """

    def __init__(self, scenario, sinks=None, *, recording=None, queue_size: int = DEFAULT_QUEUE,
                 name: str | None = None, path_points: int = 2000, start: bool = True,
                 switch_interval_s: float | None = 0.0005, every: int = 1,
                 settings: dict | None = None, spawner=None, web_server=None):
        from flightctl.viz import layout

        self.notes: list[str] = []
        self.live_sinks = 1
        self._opened = None
        if recording is None:
            parsed = sinks if sinks and isinstance(sinks[0], tuple) else parse_sinks(sinks)
            self._opened = open_recording(parsed, name=name,
                                          blueprint=layout.blueprint(scenario),
                                          settings=settings, spawner=spawner,
                                          web_server=web_server)
            recording, self.notes, self.live_sinks = (self._opened.stream, self._opened.notes,
                                                      self._opened.live_sinks)
        self.flush_failed = False
        self.rec = recording
        self.scenario = scenario
        self.queue_size = int(queue_size)
        self.every = max(1, int(every))          # log every k-th cycle (the rest: skipped)
        self.skipped = 0
        self._cycles = 0
        self.true_params = None     # t_s -> the plant's p (4,), when the caller knows it
        self.enqueued = 0
        self.dropped = 0
        self.logged = 0
        self.errors = 0
        self._queue: collections.deque = collections.deque()
        self._wake = threading.Event()
        self._stop = False
        self._writer = layout.FrameWriter(recording, scenario, path_points=path_points)
        layout.log_static(recording, scenario)
        self.write_ms: list[float] = []          # logging thread: time per frame
        self._thread = threading.Thread(target=self._run, name="flightctl-rerun", daemon=True)
        # The logging thread shares the GIL with the loop: a loop thread waking up while the
        # logger runs Python code waits up to the switch interval (CPython default 5 ms).
        # A shorter interval bounds that wait; restored by close().
        self._old_switch = None
        if switch_interval_s is not None:
            self._old_switch = sys.getswitchinterval()
            sys.setswitchinterval(min(self._old_switch, switch_interval_s))
        if start:
            self._thread.start()

    # -- loop side --------------------------------------------------------------------------
    def log_cycle(self, t_s: float, x, u, controller, *, cycle_ms: float | None = None,
                  mode: str | None = None) -> bool:
        """Enqueue this cycle (after `controller.prepare()`); False if it was dropped.

        Never blocks: copies x, u and the controller's prediction, tubes and times."""
        self._cycles += 1
        if not self.live_sinks:                  # no sink answered: nothing to copy for
            return False
        if self.every > 1 and (self._cycles - 1) % self.every:
            self.skipped += 1
            return False
        if len(self._queue) >= self.queue_size:
            self.dropped += 1
            return False
        frame = Frame.from_controller(t_s, x, u, controller, cycle_ms, mode)
        if self.true_params is not None and frame.p_hat is not None:
            frame.p_true = np.asarray(self.true_params(t_s), dtype=float)
        self._queue.append(frame)
        self.enqueued += 1
        self._wake.set()
        return True

    def on_cycle(self, t_s, x, u, controller) -> None:
        """For `sitl.closed_loop.fly(..., on_cycle=logger.on_cycle)`."""
        self.log_cycle(t_s, x, u, controller)

    def put(self, frame: Frame) -> bool:
        """Enqueue a ready frame (replay); same policy as `log_cycle`."""
        if len(self._queue) >= self.queue_size:
            self.dropped += 1
            return False
        self._queue.append(frame)
        self.enqueued += 1
        self._wake.set()
        return True

    # -- logging thread -----------------------------------------------------------------------
    def _write(self, frame: Frame) -> None:
        self._writer.write(frame, self.dropped)

    def _run(self) -> None:
        q = self._queue
        while True:
            self._wake.wait()
            self._wake.clear()
            while q:
                frame = q.popleft()
                try:
                    t0 = time.perf_counter()
                    self._write(frame)
                    self.logged += 1
                    if len(self.write_ms) < 100_000:
                        self.write_ms.append((time.perf_counter() - t0) * 1e3)
                except Exception:               # never let a bad frame kill the thread
                    self.errors += 1
                    if self.errors == 1:
                        log.exception("rerun logging failed (further errors only counted)")
                time.sleep(0)                    # hand the GIL back between frames
            if self._stop:
                return

    def close(self, timeout_s: float | None = 30.0) -> None:
        """Drain the queue (up to `timeout_s`), flush and disconnect the sinks."""
        self._stop = True
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)
            self._old_switch = None
        try:
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except Exception as exc:                # e.g. a viewer that went away
            self.flush_failed = True
            log.warning("rerun: flush incomplete: %s", exc)
        finally:
            if self._opened is not None:
                self._opened.close()
            else:
                self.rec.disconnect()
        if self.dropped:
            log.warning("rerun: %d of %d cycles dropped (logging thread behind)",
                        self.dropped, self.dropped + self.enqueued)

    def outcome(self) -> str:
        """What reached the sinks, in one line (no frame counted as logged without a sink)."""
        if self.live_sinks == 0:
            return "nothing logged: " + "; ".join(self.notes)
        text = (f"{self.logged} cycles logged, {self.dropped} dropped"
                + (f", {self.skipped} skipped (--rerun-every)" if self.skipped else ""))
        if self.flush_failed:
            text += "; delivery to a sink incomplete (see the warning above)"
        return "; ".join([text, *self.notes])

    def __enter__(self) -> TubeLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
