# Trajectory B (Sect. IV-B1): about 1.5 m/s, a zig-zag with sharp corners and climbs, so
# that, as in the paper, deviations are sustained over the whole flight, constant yaw.
kind: tracking
description: "Trajectory B: about 1.5 m/s zig-zag, constant yaw"
vehicle: iris_sim
controller: tracking_sim
start: [0.0, 0.0, 1.0]
waypoints: [[0, 0, 1], [2, 1, 1.5], [0, 2, 1.0], [2, 3, 1.5], [0, 4, 1.0], [0, 0, 1.5], [0, 0, 1.0]]
speed_m_s: 1.5
yaw: constant
duration_s: 12.0
