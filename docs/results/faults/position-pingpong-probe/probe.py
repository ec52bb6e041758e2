"""Thirteenth-session hostile input: as the ground station 255/190 (a command source,
unsigned) position-only SET_POSITION_TARGET_LOCAL_NED setpoints that alternate every 20 ms
between two points DISTANCE m apart (NED (0, 0, -1.5) and (DISTANCE, DISTANCE, -1.5) / sqrt 2
apart on each axis), each inside the envelope on its own, for DURATION s in the middle of the
mission; then one MAV_CMD_NAV_LAND. Every setpoint is accepted and the reference jumps by
DISTANCE every cycle: the vehicle must stay inside the envelope (tilt, speed, floor) and
land softly. Judged from the plant's log.
Usage: python probe.py [port] [duration_s] [distance_m]"""
import math
import sys
import time

from hw_interface._mavlink import mavlink, mavutil
from hw_interface.setpoint import encode_setpoint

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
duration_s = float(sys.argv[2]) if len(sys.argv) > 2 else 3.0
distance = float(sys.argv[3]) if len(sys.argv) > 3 else 2.0
M = mavlink
side = distance / math.sqrt(2.0)
gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                 source_component=190)
t0, n = time.time(), 0
while time.time() < t0 + duration_s:
    far = n % 2
    gcs.mav.send(encode_setpoint(gcs.mav, 1, 191, int((time.time() - t0) * 1e3),
                                 position_enu_m=(side * far, side * far, 1.5)))
    n += 1
    time.sleep(0.02)
gcs.mav.command_long_send(1, 191, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
print(f"sent {n} position setpoints alternating {distance} m apart and one NAV_LAND as "
      f"255/190 in {time.time() - t0:.2f} s")
