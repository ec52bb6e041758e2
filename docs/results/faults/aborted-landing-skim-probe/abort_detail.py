"""From the abort (LAND -> HOLD) to the trajectory (or the flight's end): the plant's climb
(max vertical speed up, max height: the overshoot above the 0.3 m margin) and the service's
cycles (floor-row slack, rotor commands, QP iterations, feedback and cycle work).
Usage: python abort_detail.py RUN_DIR..."""
import json
import sys

for D in sys.argv[1:]:
    plant = [r for r in map(json.loads, open(D + "/plant.jsonl")) if "t" in r]
    serve = [r for r in map(json.loads, open(D + "/serve.jsonl")) if "k" in r]
    ph = []
    for r in serve:
        if r["flight_t_s"] is not None and (not ph or ph[-1][1] != r["phase"]):
            ph.append((r["flight_t_s"], r["phase"]))
    t_abort = next(t for (t, p), (_, q) in zip(ph[1:], ph[:-1], strict=True)
                   if p == "hold" and q == "land")
    t_end = next((t for t, p in ph if p == "trajectory"), plant[-1]["t"])
    win = [r for r in plant if t_abort <= r["t"] < t_end]
    cyc = [r for r in serve if r["flight_t_s"] is not None and t_abort <= r["flight_t_s"] < t_end]
    slack = [r["slack"]["height"] for r in cyc
             if isinstance(r["slack"], dict) and r["slack"].get("height", 0) > 1e-7]
    print("/".join(D.rstrip("/").split("/")[-2:]),
          f"abort z {win[0]['x'][2]:.3f}: max climb {max(r['x'][5] for r in win):.2f} m/s, "
          f"max z {max(r['x'][2] for r in win):.3f} m; cycles {len(cyc)}, floor slack in "
          f"{len(slack)} (max {max(slack, default=0):.3f} m); max rotor cmd "
          f"{max(max(r['command_rad_s']) for r in cyc):.0f} rad/s; QP iterations max "
          f"{max(r['qp_iterations'] or 0 for r in cyc)}; feedback ms max "
          f"{max(r['feedback_ms'] or 0 for r in cyc):.2f}, preparation ms max "
          f"{max(r['preparation_ms'] or 0 for r in cyc):.2f}, overruns "
          f"{sum(bool(r['overrun']) for r in cyc)}")
