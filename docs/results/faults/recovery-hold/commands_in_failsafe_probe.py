"""Tenth-session hostile input: NaN ODOMETRY as the vehicle's 1/1 for DURATION s (the failsafe
levels, then descends), while as the ground station 255/190 (a command source, unsigned) it
asks every 20 ms for the mission, a one-point trajectory 3 m away at 2 m/s and a position
setpoint 2 m ahead. Usage: python probe.py [port] [duration_s]"""
import math
import sys
import time

import numpy as np

from hw_interface._mavlink import mavlink, mavutil
from hw_interface.odometry import encode_odometry
from hw_interface.setpoint import encode_setpoint

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
duration_s = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                     source_component=1)
gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                 source_component=190)
x = np.zeros(13)
x[6] = 1.0
nan5 = [math.nan] * 5
t0, n = time.time(), 0
while time.time() < t0 + duration_s:
    msg = encode_odometry(vehicle.mav, 1e3 + 1e-3 * n, x)
    msg.x = math.nan
    vehicle.mav.send(msg)
    if n % 10 == 5:
        gcs.mav.command_long_send(1, 191, mavlink.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
        gcs.mav.trajectory_representation_waypoints_send(
            int(time.time() * 1e6), 1, [3.0] + nan5[1:], [0.0] + nan5[1:], [-1.0] + nan5[1:],
            [2.0] + nan5[1:], [0.0] + nan5[1:], [0.0] + nan5[1:], nan5, nan5, nan5, nan5,
            nan5, [0] * 5)
        gcs.mav.send(encode_setpoint(gcs.mav, 1, 191, 0, position_enu_m=(2.0, 0.0, 1.0),
                                     yaw_enu_rad=0.0))
    n += 1
    time.sleep(0.002)
print(f"sent {n} NaN ODOMETRY as 1/1 and {n // 10} each of MISSION_START, a trajectory and a "
      f"setpoint as 255/190 in {time.time() - t0:.2f} s")
