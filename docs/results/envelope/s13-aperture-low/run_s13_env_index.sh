#!/bin/sh
# Session 13: the same sub-grid with the index-aligned tubes (tube_alignment=index) from the
# same frozen export of 05fcb65 ($SRC): before/after in one code base. Resumable.
#   sh run_s13_env_index.sh SCENARIO
SRC=${SRC:-/tmp/s13/frozen}
R=$(cd "$(dirname "$0")" && pwd)
cd "$SRC"
. /work/venv/bin/activate
export PYTHONPATH=$SRC FLIGHTCTL_CACHE_DIR=/work/cache/s13-aplow OPENBLAS_NUM_THREADS=1
echo "$(date +%T) start $1"
python -m flightctl.cli campaign --workers 1 --no-plots --scenario $1 --grid 3x3x3x2 --controllers st-mpc --set tube_alignment=index --out $R/subgrid-st-mpc-index/$1
echo "$(date +%T) DONE $1"
