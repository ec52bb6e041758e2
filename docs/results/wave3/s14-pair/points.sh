#!/bin/sh
# TREE OUT [EXTRA]: track-B, B-yaw at g0449, track-A at g0377, four controllers, estimation +
# pair (+ EXTRA settings, e.g. '"estimation.tube_learning": "estimator-gain"')
TREE=$1; OUT=$2
HERE=$(cd "$(dirname "$0")" && pwd)
SET="{\"estimation.enabled\": true, \"estimation.first_sample_feedback\": \"model\", \"estimation.exact_sample_noise\": \"model_error_std\"${3:+, $3}}"
cd "$TREE" || exit 1
for sc in track-B track-B-yaw track-A; do
  case $sc in track-B*) P='[[0.04,0.04,0.02,0.1]]';; *) P='[[0.04,-0.04,0.02,0.1]]';; esac
  for kind in st-mpc st-mpc-lqr zoro mpc; do
    echo "{\"scenario\": \"$sc\", \"kind\": \"$kind\", \"points\": $P}" >> "$OUT"
    PYTHONPATH=$TREE python "$HERE/../full-s9/screen.py" $sc $kind "$P" "$SET" >> "$OUT"
  done
done
echo "done $(date -u) $(uptime)" >> "$OUT"
