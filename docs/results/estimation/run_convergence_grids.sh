#!/bin/sh
# The convergence grids of README.md (adaptive MPC section), niced (resumable: each run
# skips the flights its .jsonl already has). Sub-grids of the track-A grid 5x5x3x6: every
# 15th point from the start and every 15th with the change at 4 s (30 + 30 points), with
# and without the SITL's odometry noise (with it, make_estimator builds the joint filter).
set -e
cd "$(dirname "$0")/../../.."
G="nice -n 19 python docs/results/estimation/convergence_grid.py --controllers st-mpc"
NOISE="--noise 0.002 0.01 0.001 0.01"
S="--stride 15 --change-stride 15"
$G --out convergence_grid_noise_free --cases from-start,change-at-4s $S
$G --out convergence_grid_noise $NOISE --cases from-start,change-at-4s $S
