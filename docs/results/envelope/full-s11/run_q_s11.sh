#!/bin/sh
# Session 11 queue after run_env_s10.sh: (1) aperture-low full grid, ST-MPC and zoRO with
# the aperture row's task tubes on (`task_tubes=true`), against full-s10/aperture-low
# (default task_tubes false); (2) issue 13: track-B-yaw with estimation, 4 controllers.
# Frozen main 3f21d87 (default flights equal to main 6abea55). Resumable.
while ! grep -q ALLDONE /work/logs/env_s10.log; do sleep 30; done
cd /work/wt/camp10
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp10 FLIGHTCTL_CACHE_DIR=/work/cache/camp10 OPENBLAS_NUM_THREADS=1
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots "$@"; echo "$(date +%T) end rc=$?"; }
camp --controllers st-mpc,zoro --scenario aperture-low --set task_tubes=true --out docs/results/envelope/full-s11/aperture-low-task-tubes
echo APLDONE
camp --controllers st-mpc,zoro,mpc,st-mpc-lqr --scenario track-B-yaw --estimate --out docs/results/wave3/full-s10/track-B-yaw-estimate
echo ALLDONE
