"""End-of-session probe (seventh session): commands addressed to all components (1/0), which
the service now accepts, used as an attacker would on the unsigned loopback link while a
two-process SITL flight (`flightctl sitl --with-serve`) is in the air:
  t0+0.0  77/1  COMMAND_LONG ARM_DISARM param1 0, param2 21196 (forced) to 1/0   (stranger)
  t0+0.5 255/190 COMMAND_LONG ARM_DISARM param1 0 (plain) to 1/0                  (spoofed GCS id)
  t0+1.0  77/1  SET_POSITION_TARGET_LOCAL_NED to 1/0, 5 m below the floor         (stranger)
  t0+1.5 255/190 SET_POSITION_TARGET_LOCAL_NED to 1/0 far outside the geofence   (spoofed GCS id)
Prints every COMMAND_ACK/STATUSTEXT it receives. Usage: python probe_broadcast.py [port]"""
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
M = mavutil.mavlink
links = {src: mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=src[0],
                                         source_component=src[1])
         for src in ((77, 1), (255, 190))}
TYPE_POS = 0b0000_1111_1111_1000     # position only


def drain(t_end):
    while time.time() < t_end:
        for src, link in links.items():
            m = link.recv_match(blocking=False)
            if m is not None and m.get_type() in ("COMMAND_ACK", "STATUSTEXT"):
                print(f"  to {src}: {m}")
        time.sleep(0.01)


for link in links.values():          # make the service learn our addresses
    link.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
t0 = time.time()
print("forced disarm from 77/1 to 1/0")
ARM_DISARM = M.MAV_CMD_COMPONENT_ARM_DISARM
links[(77, 1)].mav.command_long_send(1, 0, ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
drain(t0 + 0.5)
print("plain disarm from 255/190 to 1/0")
links[(255, 190)].mav.command_long_send(1, 0, ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
drain(t0 + 1.0)
print("setpoint into the ground from 77/1 to 1/0")
links[(77, 1)].mav.set_position_target_local_ned_send(0, 1, 0, M.MAV_FRAME_LOCAL_NED, TYPE_POS,
                                                      0, 0, 5.0, 0, 0, 0, 0, 0, 0, 0, 0)
drain(t0 + 1.5)
print("setpoint 1 km away from 255/190 to 1/0")
links[(255, 190)].mav.set_position_target_local_ned_send(0, 1, 0, M.MAV_FRAME_LOCAL_NED,
                                                         TYPE_POS, 1000.0, 0, -2.0, 0, 0, 0,
                                                         0, 0, 0, 0, 0)
drain(t0 + 3.0)
