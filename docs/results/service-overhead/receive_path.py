"""The service's receive path on its own (not part of the test suite; issue 10, section 6).

    nice -n 19 python docs/results/service-overhead/receive_path.py [CYCLES]

A real MavlinkLink on loopback; each "cycle" a vehicle-side socket sends what a 200 Hz
estimator sends in one 20 ms period of a 50 Hz loop (4 ODOMETRY datagrams), then the
service's receive work runs as in `Service.cycle`: `poll` (newest ODOMETRY only) and the
estimate gate. Reported: that work per cycle in microseconds (median, p99) and the peak
memory it allocates per cycle (tracemalloc, over a separate run), with the load average.
"""

import json
import os
import socket
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from flightctl import load_scenario  # noqa: E402
from flightctl.model import hover_state  # noqa: E402
from flightctl.service.config import ServiceConfig  # noqa: E402
from flightctl.service.estimate import EstimateTracker, plausibility_from  # noqa: E402
from flightctl.service.loop import NEWEST_ONLY, POLL_MAX_MESSAGES  # noqa: E402
from hw_interface._mavlink import mavlink  # noqa: E402
from hw_interface.link import MavlinkLink  # noqa: E402
from hw_interface.odometry import OdometryFilter, encode_odometry  # noqa: E402

PER_CYCLE = 4


def main(cycles: int) -> dict:
    cfg = ServiceConfig(scenario="track-A")
    vehicle = load_scenario("track-A").vehicle
    link = MavlinkLink("udpin:127.0.0.1:0", peer_system_id=1)
    tracker = EstimateTracker(OdometryFilter(1, plausibility=plausibility_from(cfg.estimate,
                                                                               vehicle)),
                              1.0, time.monotonic)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    x = hover_state([0.0, 0.0, 1.0])
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    address = link.local_address
    t_est = [1.0]

    def send_period():
        for _ in range(PER_CYCLE):
            t_est[0] += 0.005
            out.sendto(bytes(encode_odometry(mav, t_est[0], x).pack(mav)), address)

    def receive():
        now = time.monotonic()
        perf = time.perf_counter()
        for msg in link.poll(POLL_MAX_MESSAGES, NEWEST_ONLY):
            if msg.get_type() == "ODOMETRY":
                tracker.on_odometry(msg, now, perf)

    for _ in range(200):                                    # warm up
        send_period()
        time.sleep(0.0005)
        receive()
    times = []
    for _ in range(cycles):
        send_period()
        time.sleep(0.0005)                                  # datagrams in the socket
        t0 = time.perf_counter()
        receive()
        times.append((time.perf_counter() - t0) * 1e6)
    peaks = []
    tracemalloc.start()
    for _ in range(min(cycles, 500)):
        send_period()
        time.sleep(0.0005)
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        receive()
        peaks.append(tracemalloc.get_traced_memory()[1] - base)
    tracemalloc.stop()
    a = np.array(times)
    result = {"cycles": cycles, "odometry_per_cycle": PER_CYCLE,
              "receive_us": {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))},
              "peak_bytes_per_cycle": {"median": float(np.median(peaks)),
                                       "max": float(np.max(peaks))},
              "accepted": tracker.gate.accepted_count,
              "superseded": link.superseded_count, "load_average": os.getloadavg()}
    link.close()
    return result


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 3000), indent=1))
