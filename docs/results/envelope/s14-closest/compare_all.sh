#!/bin/sh
# compare.py over the harvested files (harvest_all.sh's OUT), one file at a time, into OUT.jsonl.
# Usage: sh compare_all.sh TREE QPS_DIR OUT.jsonl
TREE=$1; QPS=$2; OUT=$3
HERE=$(cd "$(dirname "$0")" && pwd)
export SAMPLE=${SAMPLE:-20} REPS=${REPS:-2}
export PYTHONPATH=$TREE OPENBLAS_NUM_THREADS=1
for tag in dive track-keep-out track-low aperture-low aperture-low-N25-Qv0.05; do
  for k in mpc st-mpc st-mpc-lqr zoro; do
    f=$QPS/$tag-$k.npz
    while [ ! -s "$f" ]; do sleep 10; done
    grep -q "\"file\": \"$tag-$k.npz\"" "$OUT" 2>/dev/null && continue
    echo "$(date +%T) $tag $k $(uptime)"
    (cd "$TREE" && python "$HERE/compare.py" "$OUT" "$f")
  done
done
echo ALLDONE
