# A keep-out box on a track: the straight first segment runs through the edge of an
# obstacle (y in [-1, 0.15] where the path is at y = 0); with the 0.3 m clearance the plan
# must step to y >= 0.45 and back. A scenario's envelope section only narrows the
# vehicle's (here: adds the box).
kind: tracking
description: "Straight track through the edge of a keep-out box, 1.5 m/s (keep-out binds)"
vehicle: iris_sim
controller: tracking_sim
start: [0.0, 0.0, 1.0]
waypoints: [[0.0, 0.0, 1.0], [5.0, 0.0, 1.0], [5.0, 3.0, 1.0]]
speed_m_s: 1.5
yaw: constant
duration_s: 6.0
envelope:
  keep_out:
    - {x_range_m: [2.0, 2.6], y_range_m: [-1.0, 0.15], z_range_m: [0.0, 3.0]}
