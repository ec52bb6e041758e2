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
"""

from __future__ import annotations

import collections
import logging
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

log = logging.getLogger("flightctl.viz")

DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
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

    @classmethod
    def from_controller(cls, t_s: float, x, u, controller, cycle_ms: float | None = None,
                        mode: str | None = None) -> Frame:
        p = controller.prediction
        tm = controller.times
        if p is None:                            # not prepared yet: the state only
            return cls(float(t_s), np.array(x, dtype=float), np.array(u, dtype=float),
                       cycle_ms=cycle_ms, mode=mode)
        return cls(float(t_s), np.array(x, dtype=float), np.array(u, dtype=float),
                   p.x.copy(), p.u.copy(), p.rho_u.copy(),
                   None if controller.kind == "mpc" else p.position_tube.copy(),
                   p.status.value, int(p.qp_iterations),
                   (tm.feedback, tm.preparation, tm.gains, tm.tubes), cycle_ms, mode)

    def to_record(self) -> dict:
        """JSON-ready fields (the optional per-cycle fields `flightctl replay` accepts)."""
        out = {}
        for key in ("x", "u", "x_pred", "u_pred", "rho_u", "position_tube"):
            v = getattr(self, key)
            if v is not None:
                out[key] = np.asarray(v).tolist()
        return out


def parse_sinks(specs) -> list[tuple[str, str | None]]:
    """`--rerun` values (lists of words) to [(kind, arg)]; raises ValueError."""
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
        else:
            raise ValueError(f"--rerun {' '.join(words)}: expected 'spawn', 'connect [URL]' "
                             "or 'save FILE.rrd'")
    return out


def open_recording(sinks, application_id: str = "flightctl", name: str | None = None,
                   blueprint=None):
    """A RecordingStream writing to every sink of `parse_sinks(...)` output."""
    import rerun as rr

    rec = rr.RecordingStream(application_id, recording_id=name)
    targets: dict = {}                   # duplicate sinks are an error in rerun: keep one
    for kind, arg in sinks:
        if kind == "spawn":
            if "spawned" not in targets:
                rr.spawn(connect=False)
                targets["spawned"] = None
            targets[("grpc", DEFAULT_URL)] = lambda: rr.GrpcSink(DEFAULT_URL)
        elif kind == "connect":
            targets[("grpc", arg)] = lambda arg=arg: rr.GrpcSink(arg)
        elif kind == "save":
            targets[("file", arg)] = lambda arg=arg: rr.FileSink(arg)
    rec.set_sinks(*[make() for make in targets.values() if make is not None],
                  default_blueprint=blueprint)
    return rec


class TubeLogger:
    """Bounded queue + logging thread. `log_cycle` is the only loop-side call.

    `sinks` is `parse_sinks` output (or raw `--rerun` values); `recording` an existing
    RecordingStream instead. `queue_size` bounds the frames waiting for the thread: live
    loops keep it small (frames are dropped, not delayed); `sim` makes it hold the whole
    flight since its loop is not real time.
    """

    def __init__(self, scenario, sinks=None, *, recording=None, queue_size: int = DEFAULT_QUEUE,
                 name: str | None = None, path_points: int = 2000, start: bool = True,
                 switch_interval_s: float | None = 0.0005, every: int = 1):
        from flightctl.viz import layout

        if recording is None:
            parsed = sinks if sinks and isinstance(sinks[0], tuple) else parse_sinks(sinks)
            recording = open_recording(parsed, name=name, blueprint=layout.blueprint(scenario))
        self.rec = recording
        self.scenario = scenario
        self.queue_size = int(queue_size)
        self.every = max(1, int(every))          # log every k-th cycle (the rest: skipped)
        self.skipped = 0
        self._cycles = 0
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
        if self.every > 1 and (self._cycles - 1) % self.every:
            self.skipped += 1
            return False
        if len(self._queue) >= self.queue_size:
            self.dropped += 1
            return False
        self._queue.append(Frame.from_controller(t_s, x, u, controller, cycle_ms, mode))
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
        except Exception as exc:                # e.g. a viewer that never answered
            log.warning("rerun: flush incomplete: %s", exc)
        finally:
            self.rec.disconnect()
        if self.dropped:
            log.warning("rerun: %d of %d cycles dropped (logging thread behind)",
                        self.dropped, self.dropped + self.enqueued)

    def __enter__(self) -> TubeLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
