#!/bin/sh
# The convergence grids of docs/results/estimation/README.md, one process at a time, niced
# (resumable: each run skips the flights its .jsonl already has).
set -e
cd "$(dirname "$0")/../../.."
G="nice -n 19 python docs/results/estimation/convergence_grid.py --controllers st-mpc"
NOISE="--noise 0.002 0.01 0.001 0.01"
$G --out convergence_grid_noise_free --cases from-start
$G --out convergence_grid_noise $NOISE --cases from-start
$G --out convergence_grid_noise_free --cases from-start,change-at-4s --stride 5
$G --out convergence_grid_noise $NOISE --cases from-start,change-at-4s --stride 5
