"""Twelfth-session hostile input: as the ground station 255/190 (a command source, unsigned)
a SET_POSITION_TARGET_LOCAL_NED holding zero velocity with a yaw rate of RATE rad/s (a
spin far beyond any airframe's), every 20 ms for DURATION s in the middle of the mission;
then one MAV_CMD_NAV_LAND. Nothing in the envelope bounds the yaw: the vehicle must stay
upright and near its point, then land softly. Judged from the plant's log.
Usage: python probe.py [port] [duration_s] [rate_rad_s]"""
import sys
import time

from hw_interface._mavlink import mavlink, mavutil

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
duration_s = float(sys.argv[2]) if len(sys.argv) > 2 else 3.0
rate = float(sys.argv[3]) if len(sys.argv) > 3 else 20.0
M = mavlink
VELOCITY_AND_YAW_RATE = (M.POSITION_TARGET_TYPEMASK_X_IGNORE
                         | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
                         | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
                         | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                         | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
                         | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                         | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                 source_component=190)
t0, n = time.time(), 0
while time.time() < t0 + duration_s:
    gcs.mav.set_position_target_local_ned_send(
        int((time.time() - t0) * 1e3), 1, 191, M.MAV_FRAME_LOCAL_NED, VELOCITY_AND_YAW_RATE,
        0, 0, 0, 0.0, 0.0, 0.0, 0, 0, 0, 0, rate)
    n += 1
    time.sleep(0.02)
gcs.mav.command_long_send(1, 191, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
print(f"sent {n} zero-velocity setpoints with yaw rate {rate} rad/s and one NAV_LAND as "
      f"255/190 in {time.time() - t0:.2f} s")
