#!/bin/sh
# track-A and A-yaw: the points where adaptive ST-MPC's full grid with the pair has its
# largest maxima (g0017, g0089), every controller, as points.sh.   sh points2.sh TREE OUT.jsonl
TREE=$1; OUT=$2
SET='{"estimation.enabled": true, "estimation.first_sample_feedback": "model", "estimation.exact_sample_noise": "model_error_std"}'
P='[[-0.04,-0.04,0.02,0.1],[-0.04,0.04,0.02,0.1]]'
cd $TREE
for sc in track-A track-A-yaw; do
  for kind in st-mpc st-mpc-lqr zoro mpc; do
    echo "{\"scenario\": \"$sc\", \"kind\": \"$kind\", \"points\": $P}" >> $OUT
    PYTHONPATH=$TREE python docs/results/wave3/full-s9/screen.py $sc $kind "$P" "$SET" >> $OUT
  done
done
echo "done $(date -u) $(uptime)" >> $OUT
