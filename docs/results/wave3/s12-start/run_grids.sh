#!/bin/bash
# The noisy convergence sub-grids (README: 30 from the start + 30 with a change at 4 s,
# ST-MPC, odometry noise 0.002 0.01 0.001 0.01, in process), base e4c643f (its default:
# the filter alone) and this branch with the opt-in start (mhe_start_samples 5,
# mhe_cycle_steps 2), niced, resumable, appended as they go.
cd /work/wt/s12-start && . /work/venv/bin/activate
D=docs/results/wave3/s12-start
A="--controllers st-mpc --noise 0.002 0.01 0.001 0.01 --cases from-start,change-at-4s --stride 15 --change-stride 15"
(cd /tmp/s12-start-base && TREE=/tmp/s12-start-base PYTHONPATH=/tmp/s12-start-base \
  FLIGHTCTL_CACHE_DIR=/work/cache/s12-start-base nice -n 10 \
  python /work/wt/s12-start/$D/convergence_grid_start.py --out grid_noise_base $A) &
(TREE=$PWD PYTHONPATH=$PWD FLIGHTCTL_CACHE_DIR=/work/cache/s12-start \
  VARIANT='{"estimation.mhe_start_samples": 5, "estimation.mhe_cycle_steps": 2}' nice -n 10 \
  python $D/convergence_grid_start.py --out grid_noise_start $A) &
wait
echo done $(date -u)
