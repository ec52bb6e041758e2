"""Eleventh-session hostile input: as the ground station 255/190 (a command source, unsigned)
a hold command (MAV_CMD_NAV_LOITER_UNLIM) every 20 ms for DURATION s in the middle of the
mission, so that every cycle re-anchors the hold at the moving vehicle's estimate; then one
MAV_CMD_NAV_LAND. The vehicle must brake to a hold without a jump and then land softly.
Judged from the plant's log. Usage: python probe.py [port] [duration_s]"""
import sys
import time

from hw_interface._mavlink import mavlink, mavutil

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
duration_s = float(sys.argv[2]) if len(sys.argv) > 2 else 1.5
gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                 source_component=190)
t0, n = time.time(), 0
while time.time() < t0 + duration_s:
    gcs.mav.command_long_send(1, 191, mavlink.MAV_CMD_NAV_LOITER_UNLIM, 0, 0, 0, 0, 0, 0, 0, 0)
    n += 1
    time.sleep(0.02)
gcs.mav.command_long_send(1, 191, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
print(f"sent {n} NAV_LOITER_UNLIM and one NAV_LAND as 255/190 in {time.time() - t0:.2f} s")
