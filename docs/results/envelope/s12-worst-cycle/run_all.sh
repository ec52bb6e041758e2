#!/bin/sh
# Every campaign setting with state rows, 4 controllers, 9 grid points + nominal each
# (index % 50 == 0 of the campaign's own runs.csv). Iterations are deterministic, so this
# may run beside the campaign; CPU is taken from the quiet calibration (model.py).
# Usage: sh run_all.sh TREE CACHE OUTDIR [KEY=VALUE ...]   (one JSON line per flight)
TREE=$1; CACHE=$2; OUT=$3; shift 3
HERE=$(cd "$(dirname "$0")" && pwd)
R=$(cd "$HERE/../../" && pwd)
mkdir -p "$OUT"
. /work/venv/bin/activate
export PYTHONPATH=$TREE FLIGHTCTL_CACHE_DIR=$CACHE OPENBLAS_NUM_THREADS=1
K=mpc,st-mpc,st-mpc-lqr,zoro
run() { tag=$1; sc=$2; csv=$3; shift 3
  [ -s "$OUT/$tag.jsonl" ] && return
  echo "$(date +%T) start $tag $(uptime)"
  (cd "$TREE" && python "$HERE/cycles.py" "$sc" $K "$R/$csv@50" "$@") > "$OUT/$tag.part" && mv "$OUT/$tag.part" "$OUT/$tag.jsonl"
  echo "$(date +%T) end $tag rc=$?"; }
run aperture-low-N25-Qv0.05 aperture-low aperture-N25-Qv0.05/runs.csv horizon=25 weights.velocity=0.05 "$@"
run aperture-low aperture-low envelope/full-s10/aperture-low/runs.csv "$@"
run dive dive envelope/full-s10/dive/runs.csv "$@"
run aperture-N25-Qv0.05 aperture aperture-N25-Qv0.05/runs.csv horizon=25 weights.velocity=0.05 "$@"
run track-keep-out track-keep-out envelope/full-s10/track-keep-out/runs.csv "$@"
run aperture-N25-Qv0.02 aperture aperture-N25-Qv0.02/runs.csv horizon=25 weights.velocity=0.02 "$@"
run aperture-N35-Qv0.05 aperture aperture-N35-Qv0.05/runs.csv horizon=35 weights.velocity=0.05 "$@"
run aperture-N35-Qv0.02 aperture aperture-N35-Qv0.02/runs.csv horizon=35 weights.velocity=0.02 "$@"
run track-low track-low envelope/full-s10/track-low/runs.csv "$@"
run track-A track-A track-A/runs.csv "$@"
echo ALLDONE
