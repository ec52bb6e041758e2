#!/bin/bash
# The estimator's cost in the service: `flightctl sitl --lockstep --with-serve --estimate`
# on track-B with the SITL's odometry noise (the joint filter; its switched update when a
# command lands inside an interval), base and branch interleaved, ROUNDS rounds; the
# service's cycle log's `estimation_ms` summarised by serve_summary.py.
#   bash serve_bench.sh OUTDIR [ROUNDS] [EXTRA sitl args]
set -u
OUT=$1; ROUNDS=${2:-2}; shift 2 2>/dev/null || shift $#
B=/work/wt/camp13; N=/work/main
. /work/venv/bin/activate
port=14871
for i in $(seq $ROUNDS); do
  for t in base new; do
    if [ $t = base ]; then T=$B; C=/work/cache/camp13; else T=$N; C=/work/cache/main; fi
    uptime >> $OUT/uptime_serve.txt
    port=$((port + 1))
    (cd $T && PYTHONPATH=$T FLIGHTCTL_CACHE_DIR=$C timeout 400 python -m flightctl.cli sitl \
       --lockstep --with-serve --estimate --scenario track-B --duration 3 \
       --noise 0.002 0.01 0.001 0.01 --connect udpout:127.0.0.1:$port \
       --serve-config $T/config/flightctl.yaml --serve-log $OUT/serve_${t}_$i.jsonl "$@" \
       > $OUT/serve_${t}_$i.out 2>&1)
  done
done
