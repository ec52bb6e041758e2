#!/bin/bash
# Instruction counts of the estimator's updates (update + tube factor, replay.py with CALLGRIND=1:
# collection on only inside them): TREE CACHE KEY OUT [SETTINGS] [extra valgrind options]
#   bash callgrind.sh /work/wt/s13-speed-base /work/cache/s13-speed-base track-B_0 /tmp/cg/base_B
set -u
TREE=$1; CACHE=$2; KEY=$3; OUT=$4; SET=${5:-"{}"}; shift 5 2>/dev/null || shift $#
D=$(cd "$(dirname "$0")" && pwd)
. /work/venv/bin/activate
cd "$TREE" && PYTHONPATH=$TREE FLIGHTCTL_CACHE_DIR=$CACHE CALLGRIND=1 \
  valgrind --tool=callgrind --collect-atstart=no --callgrind-out-file=$OUT.out "$@" \
  python $D/replay.py $D/samples.npz $KEY $OUT x "$SET" > $OUT.log 2>&1
callgrind_annotate $OUT.out 2>/dev/null | grep -m1 "PROGRAM TOTALS" >> $OUT.log
