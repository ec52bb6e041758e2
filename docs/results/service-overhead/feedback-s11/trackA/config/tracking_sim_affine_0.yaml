# Table III, "Simulations" column: trajectory tracking, cost (35).
name: tracking_sim
dt_s: 0.02
horizon: 25
weights:
  position: [80, 80, 80]
  velocity: [2, 2, 2]
  attitude: [0.01, 0.01, 1.0]
  angular_rate: [0.01, 0.01, 0.01]
  input: [1, 1, 1, 1]
terminal_weight_factor: 1.0
prox_regularisation: 0.01
param_deviation_max: [0.04, 0.04, 0.02, 0.1]
gains: riccati
tube_gains: infinite-tail   # paper | infinite-tail | receding (README, issue 14)
remark3: own-stage           # all-stages | own-stage (README, issue 14)
tube_cap_fraction: 0.75
qp:
  affine_feedback: true
  affine_feedback_steps: 0
