#!/bin/sh
# Wave 3 full grid, eighth session: what the seventh session's queue did not reach, ordered by
# what decides issue 13 first (adaptive ST-MPC at N = 35, Table VI; track-B and B-yaw with
# estimation, Table V's eight variants), then "must not get worse" (issue 11). From the frozen
# checkout /work/wt/camp8 (0cc8074; main's later commits fly the same default flights).
# Resumable: run it again and each campaign continues where it stopped.
cd /work/wt/camp8
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp8 FLIGHTCTL_CACHE_DIR=/work/cache/camp8 OPENBLAS_NUM_THREADS=1
R=docs/results/wave3/full-s7
K=mpc,st-mpc,st-mpc-lqr,zoro
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots "$@"; echo "$(date +%T) end rc=$?"; }
ap() { camp --controllers $1 --scenario aperture --set horizon=$2 --set weights.velocity=$3 --out $R/aperture-N$2-Qv$3$4 $5; }
ap st-mpc 35 0.02 -estimate-st-mpc --estimate
ap st-mpc 35 0.05 -estimate-st-mpc --estimate
camp --controllers $K --scenario track-B --estimate --out $R/track-B-estimate
camp --controllers $K --scenario track-B-yaw --estimate --out $R/track-B-yaw-estimate
camp --controllers $K --scenario track-B-yaw --out $R/track-B-yaw
ap $K 35 0.02
ap $K 35 0.05
ap mpc,st-mpc-lqr,zoro 35 0.02 -estimate-others --estimate
ap mpc,st-mpc-lqr,zoro 35 0.05 -estimate-others --estimate
echo ALLDONE
