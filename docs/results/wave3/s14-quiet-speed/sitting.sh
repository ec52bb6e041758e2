#!/bin/bash
# Quiet sitting (session 14, fresh machine, nothing else running): the estimator's in-flight
# cost, sim loop (flight_bench.py) base 9e7168b vs main, interleaved, ROUNDS rounds.
set -u
OUT=$1; ROUNDS=${2:-3}
FB=/work/main/docs/results/wave3/s13-speed/flight_bench.py
. /work/venv/bin/activate
export OPENBLAS_NUM_THREADS=1
for i in $(seq $ROUNDS); do
  for t in base main; do
    if [ $t = base ]; then T=/work/wt/camp13; C=/work/cache/camp13; else T=/work/main; C=/work/cache/main; fi
    echo "$i $t $(uptime)" >> $OUT.uptime
    (cd $T && PYTHONPATH=$T FLIGHTCTL_CACHE_DIR=$C python $FB $OUT $t)
  done
done
