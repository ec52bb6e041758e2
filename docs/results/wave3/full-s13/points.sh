#!/bin/sh
# The worst grid point of each track (track-B, B-yaw: g0449; track-A, A-yaw: g0377) flown by
# every controller with estimation and the pair, against its own nominal flight
# (full-s9/screen.py): each controller's grid maximum is at least its value there.
# sh points.sh TREE OUT.jsonl
TREE=$1; OUT=$2
SET='{"estimation.enabled": true, "estimation.first_sample_feedback": "model", "estimation.exact_sample_noise": "model_error_std"}'
cd $TREE
for sc in track-B track-B-yaw track-A track-A-yaw; do
  case $sc in track-B*) P='[[0.04,0.04,0.02,0.1]]';; *) P='[[0.04,-0.04,0.02,0.1]]';; esac
  for kind in st-mpc st-mpc-lqr zoro mpc; do
    echo "{\"scenario\": \"$sc\", \"kind\": \"$kind\", \"points\": $P}" >> $OUT
    PYTHONPATH=$TREE python docs/results/wave3/full-s9/screen.py $sc $kind "$P" "$SET" >> $OUT
  done
done
echo "done $(date -u) $(uptime)" >> $OUT
