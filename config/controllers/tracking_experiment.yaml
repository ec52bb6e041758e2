# Table III, "Experiments" column: trajectory tracking on the MikroKopter at 100 Hz.
name: tracking_experiment
dt_s: 0.025
horizon: 20
weights:
  position: [10, 10, 10]
  velocity: [1, 1, 1]
  attitude: [0.1, 0.1, 5.0]
  angular_rate: [0.01, 0.01, 0.01]
  input: [1, 1, 1, 1]
terminal_weight_factor: 1.0
prox_regularisation: 0.01
param_deviation_max: [0.03, 0.03, 0.02, 0.05]
gains: riccati
tube_gains: infinite-tail   # paper | infinite-tail | receding (README, issue 14)
remark3: own-stage           # all-stages | own-stage (README, issue 14)
tube_cap_fraction: 0.75
