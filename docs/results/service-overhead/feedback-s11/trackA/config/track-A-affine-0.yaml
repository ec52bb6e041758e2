# Trajectory A (Sect. IV-B1): waypoints joined by straight segments at about 1 m/s, with
# sharp corners (velocity jumps) that drive the rotors towards saturation, constant yaw.
# The corners combine a horizontal turn with a climb or descent so that a wrong mass or CoM
# offset asks for more thrust than the rotors have, as in Fig. 5.
kind: tracking
description: "Trajectory A: about 1 m/s, five sharp corners, constant yaw"
vehicle: iris_sim
controller: /work/wt/s11-feedback/docs/results/service-overhead/feedback-s11/trackA/config/tracking_sim_affine_0.yaml
start: [0.0, 0.0, 1.0]
waypoints: [[0, 0, 1], [2, 0, 1.6], [2, 2, 1.0], [0, 2, 1.6], [0, 0, 1.0], [2, 0, 1.0]]
speed_m_s: 1.0
yaw: constant
duration_s: 12.0
