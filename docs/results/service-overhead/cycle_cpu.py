"""What `Service.cycle` costs beyond the controller, in CPU time (not part of the test suite;
issue 10, section 6).

    python docs/results/service-overhead/cycle_cpu.py [CYCLES [OUT.json]]

One process: the service built by `build_service` from config/flightctl.yaml (ST-MPC,
N = 25, 50 Hz, the cycle log on) on a real loopback MavlinkLink, and a vehicle socket in
the same process that sends, before each cycle, what `flightctl sitl` sends in a period:
4 ODOMETRY and 4 ATTITUDE_QUATERNION (200 Hz) and a VFR_HUD, of the state the
controller's own prediction reaches (a perfect plant), so that the flight is the
controller's track-A. Each cycle runs at its 50 Hz deadline on the wall clock. Measured
per armed cycle in thread CPU time (`time.thread_time`): the whole cycle including its
records (the cycle log, the statistics), the controller's calls (feedback, preparation,
initialisation) and the difference, the service's own cost. CPU time, not wall time, so
that the figure does not depend on what else the machine runs; the same script runs
against any checkout (PYTHONPATH) for a before/after in one sitting.
"""

import json
import os
import socket
import sys
import time

import numpy as np

from flightctl.service import loop
from flightctl.service.config import load_service_config
from hw_interface._mavlink import mavlink
from hw_interface.autopilot import encode_attitude_quaternion, encode_vfr_hud
from hw_interface.odometry import encode_odometry

SUBSTEPS = 4


def main(cycles: int, config: str) -> dict:
    cfg = load_service_config(config, **{"link.device": "udpin:127.0.0.1:0",
                                         "log_path": os.devnull})
    svc = loop.build_service(cfg, arm=True)
    ctrl = svc.controller
    controller_cpu = [0.0]

    def timed(f):
        def call(*a, **k):
            c0 = time.thread_time()
            try:
                return f(*a, **k)
            finally:
                controller_cpu[0] += time.thread_time() - c0
        return call
    for name in ("feedback", "prepare", "initialize"):
        setattr(ctrl, name, timed(getattr(ctrl, name)))
    svc.start()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    address = svc.link.local_address
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    x = np.array(svc.parts.initial_state, dtype=float)
    t_est = time.monotonic()
    period = svc.period_s
    rows, modes = [], {}
    next_tick = time.monotonic()
    for k in range(cycles + 50):
        x_next = (ctrl.prediction.x[1] if svc.failsafe.armed and ctrl.prediction is not None
                  else x)
        for i in range(1, SUBSTEPS + 1):
            xi = x + (x_next - x) * (i / SUBSTEPS)
            xi[6:10] /= np.linalg.norm(xi[6:10])
            t_est += period / SUBSTEPS
            vehicle.sendto(bytes(encode_odometry(mav, t_est, xi).pack(mav)), address)
            vehicle.sendto(bytes(encode_attitude_quaternion(mav, t_est, xi[6:10],
                                                            xi[10:13]).pack(mav)), address)
        vehicle.sendto(bytes(encode_vfr_hud(mav, float(x_next[2]), float(x_next[5]))
                             .pack(mav)), address)
        x = x_next.copy()
        next_tick += period
        delay = next_tick - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        tick = time.monotonic()
        controller_cpu[0] = 0.0
        c0 = time.thread_time()
        rec = svc.cycle(k, tick, tick)
        cpu = time.thread_time() - c0
        modes[rec.mode] = modes.get(rec.mode, 0) + 1
        if k >= 50 and rec.flight_t_s is not None:      # after arming and warm-up
            rows.append((cpu * 1e3, controller_cpu[0] * 1e3, rec.work_ms,
                         rec.feedback_ms + rec.preparation_ms))
    svc.shutdown()
    a = np.array(rows)

    def stats(v):
        return {"median": float(np.median(v)), "p99": float(np.percentile(v, 99))}
    return {"cycles": len(a), "modes": modes,
            "cycle_cpu_ms": stats(a[:, 0]), "controller_cpu_ms": stats(a[:, 1]),
            "service_cpu_ms": stats(a[:, 0] - a[:, 1]),
            "work_minus_controller_wall_ms": stats(a[:, 2] - a[:, 3]),
            "load_average": os.getloadavg(), "code": loop.__file__}


if __name__ == "__main__":
    here = os.path.dirname(os.path.abspath(loop.__file__))
    result = main(int(sys.argv[1]) if len(sys.argv) > 1 else 1500,
                  os.path.join(here, "..", "..", "config", "flightctl.yaml"))
    text = json.dumps(result, indent=1)
    print(text)
    if len(sys.argv) > 2:
        with open(sys.argv[2], "w") as fh:
            fh.write(text + "\n")
