#!/bin/bash
# Replay bench (bench_start.py), one estimator per process (nothing else between its
# cycles but the replay), base e4c643f and branch interleaved, campaign paused (trap):
#   bash sitting_single.sh OUTDIR TAG
set -u
OUT=$1; TAG=$2
BR=/work/wt/s12-start; BASE=/tmp/s12-start-base
. /work/venv/bin/activate
K5='5:6:{"mhe_cycle_steps": 2}'
trap 'kill -CONT -- $(cat /work/campaign_pids) 2>/dev/null' EXIT
kill -STOP -- $(cat /work/campaign_pids) 2>/dev/null
sleep 3
base() { (cd $BASE && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=/work/cache/s12-start-base REPEAT=40 \
            python /tmp/s12-bench_start.py $OUT/bench_$TAG.jsonl "$@" > /dev/null); }
branch() { (cd $BR && PYTHONPATH=$BR FLIGHTCTL_CACHE_DIR=/work/cache/s12-start REPEAT=40 \
            python $BR/docs/results/wave3/s12-start/bench_start.py $OUT/bench_$TAG.jsonl "$@" > /dev/null); }
for i in 1 2; do
  uptime >> $OUT/uptime_$TAG.txt; base d
  uptime >> $OUT/uptime_$TAG.txt; branch "$K5"
  uptime >> $OUT/uptime_$TAG.txt; base "$K5"
  uptime >> $OUT/uptime_$TAG.txt; branch 0
done
uptime >> $OUT/uptime_$TAG.txt
kill -CONT -- $(cat /work/campaign_pids) 2>/dev/null
