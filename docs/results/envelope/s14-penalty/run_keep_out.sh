#!/bin/sh
# The s13-worst-cycle sample of track-keep-out (9 grid points + nominal, 4 controllers) with
# cycles_s14.py. Usage: sh run_keep_out.sh TREE CACHE OUT.jsonl [KEY=VALUE ...]
# (SCENARIO=dive: that scenario's sample, envelope/full-s10/dive/runs.csv, instead)
TREE=$1; CACHE=$2; OUT=$3; shift 3
HERE=$(cd "$(dirname "$0")" && pwd)
R=$(cd "$HERE/../../" && pwd)
. /work/venv/bin/activate
export PYTHONPATH=$TREE FLIGHTCTL_CACHE_DIR=$CACHE OPENBLAS_NUM_THREADS=1
echo "$(date +%T) start $OUT $(uptime)"
SC=${SCENARIO:-track-keep-out}
(cd "$TREE" && python "$HERE/cycles_s14.py" "$SC" mpc,st-mpc,st-mpc-lqr,zoro \
    "$R/envelope/full-s10/$SC/runs.csv@50" "$@") > "$OUT.part" && mv "$OUT.part" "$OUT"
echo "$(date +%T) end $OUT rc=$? $(uptime)"
