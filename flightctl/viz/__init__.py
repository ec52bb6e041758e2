"""Live tube visualisation with rerun (issue 6): one layout for sim, serve, sitl, replay.

Loop side: `TubeLogger(scenario, sinks).log_cycle(t_s, x, u, controller)` once per cycle
after the preparation phase (only enqueues); `close()` at the end. See `logger` for the
queue and sinks, `layout` for the entity paths, `replay` for service logs.
"""

from flightctl.viz.logger import DEFAULT_URL, Frame, TubeLogger, parse_sinks

__all__ = ["DEFAULT_URL", "Frame", "TubeLogger", "parse_sinks"]
