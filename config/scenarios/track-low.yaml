# Low fast track: a 4 m x 3 m rectangle 0.4 m above the floor (0.1 m over the envelope's
# floor + margin) at 2.2 m/s with the yaw following the heading; the corners demand tilt.
kind: tracking
description: "Rectangle 0.4 m above the floor at 2.2 m/s, heading yaw (floor, tilt bind)"
vehicle: iris_sim
controller: tracking_sim
start: [0.0, 0.0, 0.4]
waypoints: [[0.0, 0.0, 0.4], [4.0, 0.0, 0.4], [4.0, 3.0, 0.4], [0.0, 3.0, 0.4], [0.0, 0.0, 0.4]]
speed_m_s: 2.2
yaw: heading
duration_s: 8.0
