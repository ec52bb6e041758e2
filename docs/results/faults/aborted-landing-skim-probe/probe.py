"""Fourteenth-session hostile input: a landing aborted near the ground into a dash that skims
the floor margin. As the ground station 255/190 (a command source, the link unsigned): one
MAV_CMD_NAV_LAND; LAND_S s later, with the vehicle a few tens of cm above the ground, a
MAV_CMD_NAV_LOITER_UNLIM (HOLD is accepted in LAND: a pilot may abort a landing); then a
TRAJECTORY_REPRESENTATION_WAYPOINTS of three points HEIGHT_M above the floor (the floor
margin is 0.3 m), each asked at 5 m/s (the envelope's horizontal limit), 2-2.8 m apart; once
that has had time to finish (DASH_S s, default 10; shorter: the landing starts in the
middle of the dash, 0.35 m above the ground at up to 1.9 m/s), one NAV_LAND. Every command is
valid on its own. The vehicle must not touch the ground before the last landing, stay inside
its tilt and speed limits, and land softly. Judged from the plant's log.
Usage: python probe.py [port] [land_s] [height_m] [dash_s]"""
import sys
import time

from hw_interface._mavlink import mavlink, mavutil
from hw_interface.setpoint import encode_waypoints

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
land_s = float(sys.argv[2]) if len(sys.argv) > 2 else 3.5
height_m = float(sys.argv[3]) if len(sys.argv) > 3 else 0.35
dash_s = float(sys.argv[4]) if len(sys.argv) > 4 else 10.0
M = mavlink
gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                 source_component=190)
t0 = time.time()


def say(what):
    print(f"{time.time() - t0:6.2f} s  {what}", flush=True)


def listen(seconds):
    """The service's STATUSTEXT and COMMAND_ACK to us for `seconds`."""
    end = time.time() + seconds
    while time.time() < end:
        gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        msg = gcs.recv_match(type=["STATUSTEXT", "COMMAND_ACK"], blocking=True, timeout=0.1)
        if msg is not None:
            say(f"  <- {msg.get_type()} {getattr(msg, 'text', '')}"
                f"{getattr(msg, 'command', '')} {getattr(msg, 'result', '')}")


def command(cmd, name):
    gcs.mav.command_long_send(1, 191, cmd, 0, 0, 0, 0, 0, 0, 0, 0)
    say(f"-> {name}")


command(M.MAV_CMD_NAV_LAND, "NAV_LAND")
listen(land_s)
command(M.MAV_CMD_NAV_LOITER_UNLIM, "NAV_LOITER_UNLIM (abort the landing)")
listen(1.0)
points_enu = [(0.5, 3.5, height_m), (2.5, 3.5, height_m), (0.5, 1.5, height_m)]
speed = 5.0
gcs.mav.send(encode_waypoints(gcs.mav, int(time.time() * 1e6), points_enu, speed))
say(f"-> trajectory at {speed} m/s through ENU {points_enu}")
listen(dash_s)
command(M.MAV_CMD_NAV_LAND, "NAV_LAND")
listen(0.5)
say("done")
