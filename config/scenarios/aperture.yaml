# Narrow aperture (Sect. IV-B2): reach the goal 2 m ahead, beyond a gap whose centre is
# 0.4 m below the start height: while (x, y) is over the footprint, |z - 1.6| <= 0.1 (37).
# With the weights of Table IV the goal pulls the drone through at up to about 4 m/s, so the
# dive into the gap and the climb out of it use most of the thrust range (rotors saturate on
# the way through, ~10 % of rotor samples nominally): nominal flights of every controller
# pass (t_p about 0.62 s, the order of Table VI), while parameter errors make the MPC plan
# infeasible or the flight clip the gap. The scene is 2 m up so that the recovery after the
# gap (the MPC sees no ground) stays clear of the floor; 3 s covers the pass and recovery.
# Design notes: a gap 1.5 m ahead with the goal at 3 m made the drone reach 5-6 m/s and
# every controller crash after the gap; a 0.2-0.3 m dip left the rotors unsaturated.
kind: aperture
description: "Pass a 0.2 m high gap 0.4 m below the start height, 1 m ahead"
vehicle: iris_sim
controller: aperture
start: [0.0, 0.0, 2.0]
goal: [2.0, 0.0, 2.0]
aperture: {x_range: [0.9, 1.1], y_range: [-1.0, 1.0], center_z: 1.6, half_height: 0.1}
duration_s: 3.0
