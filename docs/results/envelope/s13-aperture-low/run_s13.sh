#!/bin/sh
# Session 13 queue (issue 11 §5, aperture-low): ST-MPC (and ST-MPC-LQR, whose tubes move
# too) with time-aligned tubes (`tube_alignment: time`), flown from a frozen export of
# commit 05fcb65 (git archive into $SRC), where `time` was the default (so the stored
# campaign.json shows no override); on later commits the default is `index` and the
# setting is passed here. Each queue resumable:
#   sh run_s13.sh A   aperture-low full grid (450), ST-MPC
#   sh run_s13.sh B   Table VI's 3x3x3x2 sub-grid of the four aperture settings, ST-MPC
#   sh run_s13.sh C   the same sub-grid, ST-MPC-LQR
SRC=${SRC:-/tmp/s13/frozen}
R=$(cd "$(dirname "$0")" && pwd)
cd "$SRC"
. /work/venv/bin/activate
export PYTHONPATH=$SRC FLIGHTCTL_CACHE_DIR=/work/cache/s13-aplow OPENBLAS_NUM_THREADS=1
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 1 --no-plots --set tube_alignment=time "$@"; echo "$(date +%T) end rc=$?"; }
ap() { camp --scenario aperture --grid 3x3x3x2 --controllers $1 --set horizon=$2 --set weights.velocity=$3 --out $R/tableVI-$1/N$2-Qv$3; }
case $1 in
A) camp --scenario aperture-low --controllers st-mpc --out $R/aperture-low-st-mpc ;;
B) for S in "25 0.02" "25 0.05" "35 0.02" "35 0.05"; do ap st-mpc $S; done ;;
C) for S in "25 0.02" "25 0.05" "35 0.02" "35 0.05"; do ap st-mpc-lqr $S; done ;;
esac
echo "$(date +%T) DONE $1"
