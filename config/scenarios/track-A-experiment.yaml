# Trajectory A flown with the experiment settings: MikroKopter (Table II, "Experiments") and
# the experiment OCP (Table III: dt 25 ms, N = 20), for the 100 Hz service measurements.
kind: tracking
description: "Trajectory A with the experiment vehicle and OCP"
vehicle: mk_experiment
controller: tracking_experiment
start: [0.0, 0.0, 1.0]
waypoints: [[0, 0, 1], [2, 0, 1.6], [2, 2, 1.0], [0, 2, 1.6], [0, 0, 1.0], [2, 0, 1.0]]
speed_m_s: 1.0
yaw: constant
duration_s: 12.0
