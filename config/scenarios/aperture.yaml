# Narrow aperture (Sect. IV-B2): reach the goal beyond a gap whose centre is 0.4 m below the
# start height; while (x, y) is over the footprint, |z - 0.6| <= 0.1 (37). The goal pulls
# the drone fast towards the gap, so the dip and climb through it ask for nearly all of the
# thrust range: nominal flights pass, wrong parameters make the rotors saturate inside it.
kind: aperture
description: "Pass a 0.2 m high gap 0.4 m below the start height, 1.5 m ahead"
vehicle: iris_sim
controller: aperture
start: [0.0, 0.0, 1.0]
goal: [3.0, 0.0, 1.0]
aperture: {x_range: [1.4, 1.6], y_range: [-1.0, 1.0], center_z: 0.6, half_height: 0.1}
duration_s: 6.0
