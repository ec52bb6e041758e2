"""The service's receive and send paths with `flightctl sitl`'s traffic (not part of the test
suite; issue 10, section 6).

    python docs/results/service-overhead/receive_mix.py [CYCLES]

A real MavlinkLink on loopback (the service built by `build_service`); per 20 ms period a
vehicle socket sends what the SITL vehicle sends: 4 ODOMETRY, 4 ATTITUDE_QUATERNION and a
VFR_HUD. Then, as in `Service.cycle`: `poll` (newest-only kinds), `Service._handle` (the
estimate gate and tracker, the degraded mode's attitude and height), the actuator command
built (`CommandOutput.encode`) and sent. Thread CPU time per part, in microseconds
(median, p99), so that before/after runs on a loaded machine stay comparable. Runs against
any checkout (PYTHONPATH).
"""
import os
import socket
import sys
import time

import numpy as np

from flightctl.model import hover_state
from flightctl.service import loop
from flightctl.service.config import load_service_config
from hw_interface._mavlink import mavlink
from hw_interface.autopilot import encode_attitude_quaternion, encode_vfr_hud
from hw_interface.odometry import encode_odometry

WARM_UP = 200


def main(cycles: int) -> None:
    config = os.path.join(os.path.dirname(os.path.abspath(loop.__file__)), "..", "..",
                          "config", "flightctl.yaml")
    svc = loop.build_service(load_service_config(config,
                                                 **{"link.device": "udpin:127.0.0.1:0"}))
    link = svc.link
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    address = link.local_address
    x = hover_state([0.0, 0.0, 1.0])
    t_est = time.monotonic()
    u = np.full(4, 0.7)
    parts = {"poll": [], "handle": [], "encode": [], "send": []}
    for i in range(cycles + WARM_UP):
        for _ in range(4):
            t_est += 0.005
            vehicle.sendto(bytes(encode_odometry(mav, t_est, x).pack(mav)), address)
            vehicle.sendto(bytes(encode_attitude_quaternion(mav, t_est, x[6:10], x[10:13])
                                 .pack(mav)), address)
        vehicle.sendto(bytes(encode_vfr_hud(mav, 1.0, 0.0).pack(mav)), address)
        time.sleep(0.0005)                                  # the datagrams in the socket
        c0 = time.thread_time()
        msgs = link.poll(loop.POLL_MAX_MESSAGES, loop.NEWEST_ONLY)
        c1 = time.thread_time()
        svc._handle(msgs, time.monotonic(), time.perf_counter())
        c2 = time.thread_time()
        msg = svc.output.encode(link.mav, u, True, time.monotonic())
        c3 = time.thread_time()
        link.send(msg)
        c4 = time.thread_time()
        if i >= WARM_UP:
            for name, dt in zip(parts, (c1 - c0, c2 - c1, c3 - c2, c4 - c3), strict=True):
                parts[name].append(dt * 1e6)
    total = 0.0
    for name, v in parts.items():
        print(f"{name:8s} median {np.median(v):7.1f} us  p99 {np.percentile(v, 99):7.1f}")
        total += float(np.median(v))
    print(f"sum of medians {total:.1f} us; accepted {svc.tracker.gate.accepted_count}; "
          f"load {os.getloadavg()}; {loop.__file__}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2000)
