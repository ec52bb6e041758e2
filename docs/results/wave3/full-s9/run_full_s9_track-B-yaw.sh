#!/bin/sh
# Wave 3 full grid, ninth session: Table V track-B-yaw without estimation (4 controllers),
# from the frozen checkout /work/wt/camp9 (c56674a: the tube fix in; main d8cd9ca flies the
# same flights). Resumable.
cd /work/wt/camp9
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp9 FLIGHTCTL_CACHE_DIR=/work/cache/camp9 OPENBLAS_NUM_THREADS=1
R=docs/results/wave3/full-s9
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots "$@"; echo "$(date +%T) end rc=$?"; }
camp --controllers st-mpc,zoro,mpc,st-mpc-lqr --scenario track-B-yaw --out $R/track-B-yaw
echo ALLDONE
