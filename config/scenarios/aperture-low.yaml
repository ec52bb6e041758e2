# Aperture close to the floor (issue 11's scene): the gap 1.5 m ahead and 0.65 m BELOW a
# start 1.2 m above the ground, |z - 0.55| <= 0.1 over the footprint (37); goal 3.2 m ahead
# at the start height. Without a flight envelope every controller passed the gap (t_p
# 0.64-0.66 s) and then flew into the ground: the plan reached 5-6 m/s and tilted past
# 60 deg, then could not brake. The default envelope (floor margin 0.3 m, tilt 45 deg,
# 5 / 3 m/s) is what keeps the recovery off the floor here.
kind: aperture
description: "Dive 0.65 m into a gap 1.5 m ahead, 0.45 m above the floor (envelope binds)"
vehicle: iris_sim
controller: aperture
start: [0.0, 0.0, 1.2]
goal: [3.2, 0.0, 1.2]
aperture: {x_range: [1.4, 1.6], y_range: [-1.0, 1.0], center_z: 0.55, half_height: 0.1}
duration_s: 3.0
