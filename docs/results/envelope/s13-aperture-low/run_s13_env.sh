#!/bin/sh
# Session 13: ST-MPC with time-aligned tubes on the 3x3x3x2 sub-grid (54 corner points of
# the full 5x5x3x6 grid) of the other envelope scenarios, against their full-s10 grids
# (index-aligned) at the same points. Frozen export of 05fcb65 ($SRC), where `time` was the
# default (later: `index`, so the setting is passed). Resumable.
#   sh run_s13_env.sh SCENARIO
SRC=${SRC:-/tmp/s13/frozen}
R=$(cd "$(dirname "$0")" && pwd)
cd "$SRC"
. /work/venv/bin/activate
export PYTHONPATH=$SRC FLIGHTCTL_CACHE_DIR=/work/cache/s13-aplow OPENBLAS_NUM_THREADS=1
echo "$(date +%T) start $1"
python -m flightctl.cli campaign --workers 1 --no-plots --scenario $1 --grid 3x3x3x2 --controllers st-mpc --set tube_alignment=time --out $R/subgrid-st-mpc/$1
echo "$(date +%T) DONE $1"
