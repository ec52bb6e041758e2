#!/bin/sh
# Session 13, ST-MPC-LQR (its tubes move with tube_alignment: time too): Table VI's
# 3x3x3x2 sub-grid of the four aperture settings with the aperture row's task tubes, from
# the frozen export of 05fcb65 ($SRC). Resumable.
SRC=${SRC:-/tmp/s13/frozen}
R=$(cd "$(dirname "$0")" && pwd)
cd "$SRC"
. /work/venv/bin/activate
export PYTHONPATH=$SRC FLIGHTCTL_CACHE_DIR=/work/cache/s13-aplow OPENBLAS_NUM_THREADS=1
for S in "25 0.02" "25 0.05" "35 0.02" "35 0.05"; do
  set -- $S
  echo "$(date +%T) start N$1 Q_v $2"
  python -m flightctl.cli campaign --workers 1 --no-plots --scenario aperture --grid 3x3x3x2 --controllers st-mpc-lqr --set horizon=$1 --set weights.velocity=$2 --set task_tubes=true --out $R/tableVI-st-mpc-lqr-tt/N$1-Qv$2
done
echo "$(date +%T) DONE LQR"
