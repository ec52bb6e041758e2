"""Ninth-session probe: two spoofed kinds of packet as the vehicle's own 1/1 on the unsigned
link while a two-process SITL flight is in the air. First ODOMETRY with a NaN position, one
every 2 ms for DROP s (each cycle's newest is a spoofed one: INVALID, the failsafe flies LEVEL),
then one HEARTBEAT of the vehicle with the armed flag clear (its land detector's report).
Judged from the plant's log (`--log`), not from the service.
Usage: python probe.py [port] [drop_s]"""
import math
import sys
import time

import numpy as np

from hw_interface._mavlink import mavlink, mavutil
from hw_interface.odometry import encode_odometry

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
drop_s = float(sys.argv[2]) if len(sys.argv) > 2 else 0.06
link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                  source_component=1)
x = np.zeros(13)
x[6] = 1.0
t0 = time.time()
n = 0
while time.time() < t0 + drop_s:
    msg = encode_odometry(link.mav, 1e3 + 1e-3 * n, x)
    msg.x = math.nan                # finite only on our side: the encoder refuses NaN
    link.mav.send(msg)
    n += 1
    time.sleep(0.002)
link.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                        mavlink.MAV_STATE_ACTIVE)
print(f"sent {n} NaN ODOMETRY in {time.time() - t0:.3f} s, then a disarmed HEARTBEAT, as 1/1")
