# Narrow aperture (Sect. IV-B2): reach the goal 2 m ahead, beyond a gap whose centre is
# 0.4 m ABOVE the start height: while (x, y) is over the footprint, |z - 2.4| <= 0.1 (37).
# With the weights of Table IV the goal pulls the drone through at about 4 m/s, so the climb
# into the gap runs the rotors at their maximum speed on the way (the saturation of Fig. 5):
# nominal flights of every controller and every Table VI setting pass (t_p 0.62-0.68 s, the
# order of Table VI); a wrong mass or CoM offset eats into the thrust the climb needs, which
# is what the input tubes reserve.
# Design notes: a gap 1.5 m ahead with the goal at 3 m made the drone reach 5-6 m/s and
# crash after the gap; a 0.2-0.3 m offset left the rotors unsaturated; a gap BELOW the start
# (aperture-dive.yaml) makes the plan cut the motors, where the lower tightened bound is
# what binds. The scene is 2 m up so that the recovery after the gap (the MPC sees no
# ground) stays clear of the floor; 3 s covers the pass and the recovery.
kind: aperture
description: "Climb 0.4 m into a 0.2 m high gap 1 m ahead (upper input bound binds)"
vehicle: iris_sim
controller: aperture
start: [0.0, 0.0, 2.0]
goal: [2.0, 0.0, 2.0]
aperture: {x_range: [0.9, 1.1], y_range: [-1.0, 1.0], center_z: 2.4, half_height: 0.1}
duration_s: 3.0
# The paper's manoeuvre flies at the vehicle's physical tilt limit (iris_sim.yaml: 51 deg),
# not the 45 deg default: under a payload error it needs up to about 50 deg, and at 45 the
# plan cannot make the gap (docs/results/wave2/README.md, "Why").
envelope: {max_tilt_deg: 51.0}
