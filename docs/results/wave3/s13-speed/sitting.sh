#!/bin/bash
# One timing sitting, base (9e7168b, /work/wt/s13-speed-base) and this branch interleaved
# (A/B/A/B), ROUNDS rounds: the in-flight bench (flight_bench.py: 4 noisy track-B ST-MPC
# flights of 2 s per process, default settings and the short start K = 5, cs 2), then
# the replay (replay.py, recorded track-B flight, 5 repeats) warm and cold (EVICT=32 MB
# written between updates). uptime before each process in OUT/uptime_TAG.txt.
#   bash sitting.sh OUTDIR TAG [ROUNDS]
set -u
OUT=$1; TAG=$2; ROUNDS=${3:-2}
D=$(cd "$(dirname "$0")" && pwd)
B=/work/wt/s13-speed-base; N=/work/wt/s13-speed
. /work/venv/bin/activate
K5='{"mhe_start_samples": 5, "mhe_cycle_steps": 2}'
U() { uptime >> $OUT/uptime_$TAG.txt; }
run() {  # tree label script args...
  local t=$1; shift
  if [ $t = base ]; then T=$B; C=/work/cache/s13-speed-base; else T=$N; C=/work/cache/s13-speed; fi
  U; (cd $T && PYTHONPATH=$T FLIGHTCTL_CACHE_DIR=$C "$@")
}
for i in $(seq $ROUNDS); do
  for t in base new; do
    run $t python $D/flight_bench.py $OUT/flight_$TAG.jsonl $t-default
    run $t python $D/flight_bench.py $OUT/flight_$TAG.jsonl $t-k5 "$K5"
  done
  for t in base new; do
    run $t env REPEAT=5 python $D/replay.py $D/samples.npz track-B_0 $OUT/replay_$TAG.jsonl $t-warm
    run $t env REPEAT=5 EVICT=32 python $D/replay.py $D/samples.npz track-B_0 $OUT/replay_$TAG.jsonl $t-cold
  done
done
U
