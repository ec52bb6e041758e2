# A dive at the floor: from 3 m down to a reference 0.2 m above the ground (below the
# envelope's floor + margin, 0.3 m) at 2.5 m/s (vz 2.35 m/s), then along the floor. The
# envelope must pull the vehicle out of the dive in time and hold it at the margin.
kind: tracking
description: "Dive from 3 m to 0.2 m at 2.5 m/s, then skim the floor (floor, vz bind)"
vehicle: iris_sim
controller: tracking_sim
start: [0.0, 0.0, 3.0]
waypoints: [[0.0, 0.0, 3.0], [1.0, 0.0, 0.2], [4.0, 0.0, 0.2]]
speed_m_s: 2.5
yaw: constant
duration_s: 4.0
