# Table IV: regulation through the aperture, cost (36) with terminal weight 10.
# N in {25, 35} and Q_v in {0.02, 0.05} are the Table VI settings (override with --set).
name: aperture
dt_s: 0.02
horizon: 25
weights:
  position: [1, 1, 1]
  velocity: [0.02, 0.02, 0.02]
  attitude: [0.01, 0.01, 0.01]
  angular_rate: [0.01, 0.01, 0.01]
  input: [0.5, 0.5, 0.5, 0.5]
terminal_weight_factor: 10.0
prox_regularisation: 0.01
param_deviation_max: [0.02, 0.02, 0.01, 0.1]
gains: riccati
tube_gains: infinite-tail   # paper | infinite-tail | receding (README, issue 14)
remark3: own-stage           # all-stages | own-stage (README, issue 14)
tube_cap_fraction: 0.75
# The aperture row (38) holds on every stage whose guess would reach the gap's footprint
# within 0.1 s at its own velocity, not only on those over it: at N = 25 (0.5 s) the plan
# otherwise sees the gap only once its guess is over it and, until then, plans a dash that
# starts the climb too late (issue 11; docs/results/envelope/lookahead/README.md).
aperture_lookahead_s: 0.1
