"""Ninth-session probe: spoofed as the vehicle's own 1/1 on the unsigned link while a
two-process SITL flight is in the air: ODOMETRY with a NaN position (each cycle's newest, so
the estimate is INVALID and the service's failsafe flies the level-and-descend regulator on
the autopilot's ATTITUDE_QUATERNION and VFR_HUD), ATTITUDE_QUATERNION that says the vehicle
is rolled by ROLL_DEG at rest (unless ROLL_DEG is "none") and VFR_HUD that says it climbs
at CLIMB m/s (unless "none"), every 2 ms for DURATION s. Judged from the plant's log.
Usage: python probe.py [port] [duration_s] [roll_deg|none] [climb_m_s|none]"""
import math
import sys
import time

import numpy as np

from hw_interface._mavlink import mavutil
from hw_interface.odometry import encode_odometry

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
duration_s = float(sys.argv[2]) if len(sys.argv) > 2 else 2.0
roll_deg = sys.argv[3] if len(sys.argv) > 3 else "40"
climb_m_s = sys.argv[4] if len(sys.argv) > 4 else "none"
link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                  source_component=1)
other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                   source_component=197)   # telemetry from another component
x = np.zeros(13)
x[6] = 1.0
if roll_deg != "none":
    half = math.radians(float(roll_deg)) / 2
    q_ned_frd = [math.cos(half), math.sin(half), 0.0, 0.0]     # rolled about body x
t0 = time.time()
n = 0
while time.time() < t0 + duration_s:
    msg = encode_odometry(link.mav, 1e3 + 1e-3 * n, x)
    msg.x = math.nan                # finite only on our side: the encoder refuses NaN
    link.mav.send(msg)
    if roll_deg != "none":
        other.mav.attitude_quaternion_send(int((time.time() - t0) * 1e3) & 0xFFFFFFFF,
                                          *q_ned_frd, 0.0, 0.0, 0.0)
    if climb_m_s != "none":
        other.mav.vfr_hud_send(0.0, 0.0, 0, 50, 1.5, float(climb_m_s))   # alt 1.5 m
    n += 1
    time.sleep(0.002)
print(f"sent {n} each of NaN ODOMETRY, ATTITUDE_QUATERNION (roll {roll_deg} deg) and "
      f"VFR_HUD (climb {climb_m_s} m/s) as 1/1 in {time.time() - t0:.2f} s")
