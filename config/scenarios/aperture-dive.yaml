# Narrow aperture, DIVE variant (the first design, kept for the record): reach the goal 2 m
# ahead, beyond a gap whose centre is 0.4 m BELOW the start height: while (x, y) is over
# the footprint, |z - 1.6| <= 0.1 (37). To drop into the gap in time the plan cuts the
# rotors to zero for a few stages, so the binding input bound is the LOWER one. Campaigns
# (docs/results/aperture-dive-*): here standard MPC succeeds most often and ST-MPC's QP
# becomes infeasible more often. In one failing QP examined, the lower tightened bound
# u_min + rho forbade the motor cut the nominal MPC still has (with only that bound
# untightened it solved); in eight others, even removing all tightening left them
# infeasible (ST-MPC's more cautious plan reached the gap higher and later).
kind: aperture
description: "Dive 0.4 m into a 0.2 m high gap 1 m ahead (lower input bound binds)"
vehicle: iris_sim
controller: aperture
start: [0.0, 0.0, 2.0]
goal: [2.0, 0.0, 2.0]
aperture: {x_range: [0.9, 1.1], y_range: [-1.0, 1.0], center_z: 1.6, half_height: 0.1}
duration_s: 3.0
