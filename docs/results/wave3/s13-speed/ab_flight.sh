#!/bin/bash
# Interleaved in-flight profile (profile_flight.py), base tree and this tree, ROUNDS times:
#   bash ab_flight.sh OUT.jsonl [ROUNDS] [SETTINGS]     (appends; prints the per-flight medians)
set -u
OUT=$1; ROUNDS=${2:-2}; SET=${3:-"{}"}
D=$(cd "$(dirname "$0")" && pwd)
B=/work/wt/s13-speed-base; N=/work/wt/s13-speed
. /work/venv/bin/activate
for i in $(seq $ROUNDS); do
  for t in base new; do
    if [ $t = base ]; then T=$B; C=/work/cache/s13-speed-base; else T=$N; C=/work/cache/s13-speed; fi
    echo "$t $(uptime)"
    (cd $T && PYTHONPATH=$T FLIGHTCTL_CACHE_DIR=$C python $D/profile_flight.py $OUT /tmp/s13-ab-$t.npz "$SET" | sed "s/^/$t /")
  done
done
