"""End-of-session probe (eighth session): spoofed estimator resets on the unsigned loopback link
while a two-process SITL flight (`flightctl sitl --with-serve`) is in the air. The gate accepts
a change of ODOMETRY's reset_counter as an estimator reset before its time and step checks
(issue 10 Sect. 1), so an attacker who sends as the vehicle's system id (1) with another
counter is not held by the time order or the step limit. The probe sends, for DURATION s at
RATE Hz, ODOMETRY from 1/COMPONENT (default 197; 1 is the vehicle's own estimator's
sender, ninth session) of a hover 1.5-2 m away from the track (plausible: inside the
flight volume, at rest), reset_counter 1 (the vehicle's is 0), time_usec counting from 1 ms.
Judged from the plant's log (`--log`), not from the service.
Usage: python probe_reset_flood.py [port] [duration_s] [rate_hz] [component]"""
import sys
import time

import numpy as np

from hw_interface._mavlink import mavutil
from hw_interface.odometry import encode_odometry

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
duration_s = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
rate_hz = float(sys.argv[3]) if len(sys.argv) > 3 else 100.0
component = int(sys.argv[4]) if len(sys.argv) > 4 else 197
link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                  source_component=component)
x = np.zeros(13)
x[0:3] = (0.5, 0.5, 1.2)       # ENU m: hover, at rest, level
x[6] = 1.0
t0 = time.time()
n = 0
while time.time() < t0 + duration_s:
    msg = encode_odometry(link.mav, 1e-3 * (n + 1), x, reset_counter=1)
    link.mav.send(msg)
    n += 1
    time.sleep(max(0.0, t0 + n / rate_hz - time.time()))
print(f"sent {n} spoofed ODOMETRY (reset_counter 1) as 1/{component} in "
      f"{time.time() - t0:.2f} s")
