#!/bin/sh
# Closed-loop NEES, track-B, ST-MPC, 20 prior draws (seed 1), odometry noise: base (db1bd49)
# and this branch with the moving-horizon start. sh run_nees.sh BASE_TREE OUT_DIR (niced)
BASE=$1; OUT=$2
H=$(cd "$(dirname "$0")" && pwd)
TREE=$(cd "$H/../../../.." && pwd)
NOISE='[0.002, 0.01, 0.001, 0.01]'
P=$TREE/docs/results/wave3/s10-consistency/nees_closed_loop.py
[ -n "$SKIP_BASE" ] || PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=/work/cache/s10-mhe-base nice -n 5 python $P $OUT/nees_base.jsonl track-B st-mpc prior:20:1 '{}' "$NOISE"
PYTHONPATH=$TREE nice -n 5 python $P $OUT/nees_mhe25.jsonl track-B st-mpc prior:20:1 '{"estimation.mhe_start_samples": 25}' "$NOISE"
PYTHONPATH=$TREE nice -n 5 python $P $OUT/nees_mhe25_q.jsonl track-B st-mpc prior:20:1:0.25 '{"estimation.mhe_start_samples": 25, "estimation.prior_std_factor": 0.25}' "$NOISE"
PYTHONPATH=$TREE nice -n 5 python $P $OUT/nees_mhe25_A.jsonl track-A st-mpc prior:20:1 '{"estimation.mhe_start_samples": 25}' "$NOISE"
