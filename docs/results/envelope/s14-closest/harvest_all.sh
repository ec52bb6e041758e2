#!/bin/sh
# The sample of s13-worst-cycle (9 grid points + nominal per setting, 4 controllers) with
# s13's candidate settings, every soft-solver call recorded by harvest.py into OUT/.
# Usage: sh harvest_all.sh TREE OUT "SETTINGS..."
TREE=$1; OUT=$2; ONLY=$3
HERE=$(cd "$(dirname "$0")" && pwd)
R=$(cd "$HERE/../../" && pwd)
export PYTHONPATH=$TREE OPENBLAS_NUM_THREADS=1
CAND="qp.scaled_hard_attempt=true qp.hard_attempt_after_slack=true qp.untightened_soft_after_slack=true qp.soft_max_iter_in=50"
mkdir -p "$OUT"
for tag in $ONLY; do
  case $tag in
    aperture-low-N25-Qv0.05) sc=aperture-low; csv=aperture-N25-Qv0.05/runs.csv; ex="horizon=25 weights.velocity=0.05";;
    aperture-N25-Qv0.05) sc=aperture; csv=aperture-N25-Qv0.05/runs.csv; ex="horizon=25 weights.velocity=0.05";;
    *) sc=$tag; csv=envelope/full-s10/$tag/runs.csv; ex="";;
  esac
  for k in mpc st-mpc st-mpc-lqr zoro; do
    [ -s "$OUT/$tag-$k.npz" ] && continue
    echo "$(date +%T) $tag $k $(uptime)"
    (cd "$TREE" && python "$HERE/harvest.py" "$sc" $k "$R/$csv@50" "$OUT/$tag-$k.npz" $CAND $ex)
  done
done
echo ALLDONE
