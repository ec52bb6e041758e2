#!/bin/sh
# Session 12 queue, after run_tt_s12.sh: Table V track-B-yaw WITHOUT estimation on the full
# grid (4 controllers; wave 3 has only the estimation rows, full-s10). Frozen e4c643f. Resumable.
while ! grep -q ALLDONE /work/logs/tt_s12.log; do sleep 30; done
cd /work/wt/camp12
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp12 FLIGHTCTL_CACHE_DIR=/work/cache/camp12 OPENBLAS_NUM_THREADS=1
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots "$@"; echo "$(date +%T) end rc=$?"; }
camp --controllers st-mpc,zoro,mpc,st-mpc-lqr --scenario track-B-yaw --out docs/results/wave3/full-s12/track-B-yaw
echo ALLDONE
