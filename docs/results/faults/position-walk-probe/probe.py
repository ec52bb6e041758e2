"""Thirteenth-session hostile input: as the ground station 255/190 position-only
SET_POSITION_TARGET_LOCAL_NED setpoints that walk STEP m east every 20 ms (each just under
the 1 m jump limit from the reference the last one set: a reference at STEP / 0.02 m/s) for
STEPS setpoints from the vehicle's start, then the last point held for 2 s by repeating it;
then one MAV_CMD_NAV_LAND. Judged from the plant's log.
Usage: python probe.py [port] [steps] [step_m]"""
import sys
import time

from hw_interface._mavlink import mavlink, mavutil
from hw_interface.setpoint import encode_setpoint

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 5
step = float(sys.argv[3]) if len(sys.argv) > 3 else 0.9
M = mavlink
gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                 source_component=190)
t0, n = time.time(), 0
east = 0.0
for k in range(steps + 100):              # the walk, then 2 s holding its end
    east = step * min(k, steps)
    gcs.mav.send(encode_setpoint(gcs.mav, 1, 191, int((time.time() - t0) * 1e3),
                                 position_enu_m=(east, 0.0, 1.5)))   # position only
    n += 1
    time.sleep(0.02)
gcs.mav.command_long_send(1, 191, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
print(f"sent {n} position setpoints walking {step} m east per 20 ms for {steps} steps "
      f"(to {east:.1f} m) and one NAV_LAND as 255/190 in {time.time() - t0:.2f} s")
