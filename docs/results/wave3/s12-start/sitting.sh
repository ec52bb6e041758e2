#!/bin/bash
# One timing sitting (campaign paused, with the trap), base e4c643f and branch interleaved:
# replay bench (bench_start.py) then flight bench (flight_bench.py), uptime beside each.
#   bash sitting.sh OUTDIR TAG
set -u
OUT=$1; TAG=$2
BR=/work/wt/s12-start; BASE=/tmp/s12-start-base
. /work/venv/bin/activate
K5='5:6:{"mhe_cycle_steps": 2}'
trap 'kill -CONT -- $(cat /work/campaign_pids)' EXIT
kill -STOP -- $(cat /work/campaign_pids)
sleep 3
for i in 1 2; do
  uptime >> $OUT/uptime_$TAG.txt
  (cd $BASE && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=/work/cache/s12-start-base REPEAT=40 \
     python /tmp/s12-bench_start.py $OUT/bench_$TAG.jsonl d "$K5" > /dev/null)
  (cd $BR && PYTHONPATH=$BR FLIGHTCTL_CACHE_DIR=/work/cache/s12-start REPEAT=40 \
     python $BR/docs/results/wave3/s12-start/bench_start.py $OUT/bench_$TAG.jsonl ${BRSPEC:-d} 0 > /dev/null)
done
for i in 1 2; do
  uptime >> $OUT/uptime_$TAG.txt
  (cd $BASE && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=/work/cache/s12-start-base \
     python /tmp/s12-flight_bench.py $OUT/flight_$TAG.jsonl base-default)
  (cd $BR && PYTHONPATH=$BR FLIGHTCTL_CACHE_DIR=/work/cache/s12-start \
     python $BR/docs/results/wave3/s12-start/flight_bench.py $OUT/flight_$TAG.jsonl branch-default ${BRSET:-})
  (cd $BASE && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=/work/cache/s12-start-base \
     python /tmp/s12-flight_bench.py $OUT/flight_$TAG.jsonl base-k5 '{"mhe_start_samples": 5, "mhe_cycle_steps": 2}')
done
uptime >> $OUT/uptime_$TAG.txt
kill -CONT -- $(cat /work/campaign_pids)
