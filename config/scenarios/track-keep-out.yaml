# A keep-out box on a track: an obstacle inside the corner of an L-shaped track (the
# reference passes 0.05 m from it, inside its 0.3 m clearance). Without the box a
# plan cuts the corner through it; the envelope's keep-out rows (the face each stage's guess is
# outside of, flightctl/envelope.py) keep every stage out of the box and its clearance. A
# scenario's envelope section only narrows the vehicle's (here: adds the box).
kind: tracking
description: "L-shaped track at 2 m/s round a keep-out box inside the corner (keep-out binds)"
vehicle: iris_sim
controller: tracking_sim
start: [0.0, 0.0, 1.0]
waypoints: [[0.0, 0.0, 1.0], [4.0, 0.0, 1.0], [4.0, 4.0, 1.0]]
speed_m_s: 2.0
yaw: constant
duration_s: 5.0
envelope:
  keep_out:
    - {x_range_m: [3.0, 3.95], y_range_m: [0.05, 3.0], z_range_m: [0.0, 3.0]}
