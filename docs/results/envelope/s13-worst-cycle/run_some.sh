#!/bin/sh
# s12's run_all.sh (the same flights: 9 grid points + nominal, 4 controllers) for the
# settings named in ONLY (default: all), in that order, with s12's cycles.py.
# Usage: ONLY="track-keep-out dive" sh run_some.sh TREE CACHE OUTDIR [KEY=VALUE ...]
TREE=$1; CACHE=$2; OUT=$3; shift 3
HERE=$(cd "$(dirname "$0")" && pwd)
S12=$HERE/../s12-worst-cycle
R=$(cd "$HERE/../../" && pwd)
mkdir -p "$OUT"
. /work/venv/bin/activate
export PYTHONPATH=$TREE FLIGHTCTL_CACHE_DIR=$CACHE OPENBLAS_NUM_THREADS=1
K=${KINDS:-mpc,st-mpc,st-mpc-lqr,zoro}
ONLY=${ONLY:-"aperture-low-N25-Qv0.05 aperture-low dive aperture-N25-Qv0.05 track-keep-out aperture-N25-Qv0.02 aperture-N35-Qv0.05 aperture-N35-Qv0.02 track-low track-A"}
run() { tag=$1; sc=$2; csv=$3; shift 3
  [ "$tag" = "$NOW" ] || return
  [ -s "$OUT/$tag.jsonl" ] && return
  echo "$(date +%T) start $tag $(uptime)"
  (cd "$TREE" && python "$S12/cycles.py" "$sc" $K "$R/$csv@50" "$@") > "$OUT/$tag.part" && mv "$OUT/$tag.part" "$OUT/$tag.jsonl"
  echo "$(date +%T) end $tag rc=$?"; }
for NOW in $ONLY; do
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
done
echo ALLDONE
