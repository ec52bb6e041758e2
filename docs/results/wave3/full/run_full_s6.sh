#!/bin/sh
# Wave 3 full-grid Table VI and ST-MPC's Table V rows with the sixth session's defaults
# (aperture look-ahead 0.1 s, task_tube_gains all-stages, initial_tube_iterations 2), from the
# frozen checkout /work/wt/camp7 (main after the three merges). Resumable.
cd /work/wt/camp7
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp7 FLIGHTCTL_CACHE_DIR=/work/cache/camp7 OPENBLAS_NUM_THREADS=1
R=docs/results/wave3/full-s6
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots "$@"; echo "$(date +%T) end rc=$?"; }
ap() { camp --scenario aperture --controllers mpc,st-mpc,st-mpc-lqr,zoro --set horizon=$1 --set weights.velocity=$2 --out $R/aperture-N$1-Qv$2; }
ap 25 0.02
ap 25 0.05
camp --scenario track-A --controllers st-mpc --out $R/track-A
camp --scenario track-A --controllers st-mpc --estimate --out $R/track-A-estimate
ap 35 0.02
ap 35 0.05
for T in track-A-yaw track-B track-B-yaw; do camp --scenario $T --controllers st-mpc --out $R/$T; done
echo ALLDONE
