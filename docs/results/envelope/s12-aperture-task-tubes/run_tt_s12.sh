#!/bin/sh
# Session 12 queue (issue 11 §2/§5): the aperture row's task tubes (task_tubes=true) on
# Table VI's four settings, A/B in one frozen checkout of main e4c643f, on the 3x3x3x2
# sub-grid of the full 5x5x3x6 grid (54 points, a subset of its points), ST-MPC, ST-MPC-LQR
# and zoRO (MPC has no tubes: its flights do not move). Resumable. Runs after run_q_s11.sh.
while ! grep -q ALLDONE /work/logs/q_s11.log; do sleep 30; done
cd /work/wt/camp12
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp12 FLIGHTCTL_CACHE_DIR=/work/cache/camp12 OPENBLAS_NUM_THREADS=1
R=docs/results/envelope/s12-aperture-task-tubes
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots "$@"; echo "$(date +%T) end rc=$?"; }
ap() { camp --scenario aperture --grid 3x3x3x2 --controllers st-mpc,st-mpc-lqr,zoro --set horizon=$1 --set weights.velocity=$2 --set task_tubes=$3 --out $R/N$1-Qv$2-tt-$3; }
for S in "25 0.02" "25 0.05" "35 0.02" "35 0.05"; do ap $S true; ap $S false; done
echo ALLDONE
