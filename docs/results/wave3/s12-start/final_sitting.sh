#!/bin/bash
# The final timing sitting (campaign paused with the trap, < 5 min), base e4c643f and
# branch interleaved: replay bench, one estimator per process (bench_start.py: base d,
# branch K5, base K5, branch 0), twice; then the flight bench (flight_bench.py: base d,
# branch K5, base K5), twice; uptime before each process.
#   bash final_sitting.sh OUTDIR TAG
set -u
OUT=$1; TAG=$2
BR=/work/wt/s12-start; BASE=/tmp/s12-start-base
. /work/venv/bin/activate
K5='5:6:{"mhe_cycle_steps": 2}'; K5J='{"mhe_start_samples": 5, "mhe_cycle_steps": 2}'
trap 'kill -CONT -- $(cat /work/campaign_pids) 2>/dev/null' EXIT
kill -STOP -- $(cat /work/campaign_pids) 2>/dev/null
sleep 3
U() { uptime >> $OUT/uptime_$TAG.txt; }
rb() { U; (cd $BASE && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=/work/cache/s12-start-base REPEAT=40 \
            python /tmp/s12-bench_start.py $OUT/bench_$TAG.jsonl "$@" > /dev/null); }
rr() { U; (cd $BR && PYTHONPATH=$BR FLIGHTCTL_CACHE_DIR=/work/cache/s12-start REPEAT=40 \
            python $BR/docs/results/wave3/s12-start/bench_start.py $OUT/bench_$TAG.jsonl "$@" > /dev/null); }
fb() { U; (cd $BASE && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=/work/cache/s12-start-base \
            python /tmp/s12-flight_bench.py $OUT/flight_$TAG.jsonl "$@"); }
fr() { U; (cd $BR && PYTHONPATH=$BR FLIGHTCTL_CACHE_DIR=/work/cache/s12-start \
            python $BR/docs/results/wave3/s12-start/flight_bench.py $OUT/flight_$TAG.jsonl "$@"); }
for i in 1 2; do rb d; rr "$K5"; rb "$K5"; rr 0; done
for i in 1 2; do fb base-default; fr branch-k5 "$K5J"; fb base-k5 "$K5J"; done
U
kill -CONT -- $(cat /work/campaign_pids) 2>/dev/null
