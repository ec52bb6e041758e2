#!/bin/sh
# Default flights, `flightctl sim --json`, for a tree and optional settings.
# Usage: sh sims.sh TREE CACHE OUTDIR [--set K=V ...]
TREE=$1; CACHE=$2; OUT=$3; shift 3
mkdir -p "$OUT"
. /work/venv/bin/activate
export PYTHONPATH=$TREE FLIGHTCTL_CACHE_DIR=$CACHE OPENBLAS_NUM_THREADS=1
cd "$TREE" || exit 1
for s in aperture aperture-low dive track-keep-out track-low track-A track-B; do
  for c in mpc st-mpc st-mpc-lqr zoro; do
    [ -s "$OUT/$s-$c.json" ] || python -m flightctl.cli sim --scenario $s --controller $c "$@" --json "$OUT/$s-$c.json" > /dev/null 2>&1
  done
done
echo SIMSDONE
