#!/bin/sh
# Issue 14 section 2: gains + tubes cost, before (a copy of main at db00064) and after (this
# tree), interleaved so both see the same machine. From the repository root:
#   git archive db00064 | (mkdir -p /tmp/before && tar -x -C /tmp/before)
#   git archive HEAD | (mkdir -p /tmp/after && tar -x -C /tmp/after)
#   nohup sh docs/results/tube_gains_bench/run_bench.sh /tmp/before 3 /tmp/after > /tmp/bench.log 2>&1 &
# Writes docs/results/tube_gains_bench/<scenario>-<before|after>-<round>.{json,txt}, each with
# the load average (uptime) before and after it.
set -u
BEFORE=$1
ROUNDS=${2:-3}
OUT=docs/results/tube_gains_bench
AFTER=${3:-$(pwd)}   # the tree measured as "after" (default: this one)
REPO=$(pwd)
bench() {  # bench TREE LABEL SCENARIO ROUND CONTROLLERS
  echo "$(uptime)" > "$OUT/$3-$2-$4.txt"
  (cd "$1" && PYTHONPATH="$1" FLIGHTCTL_CACHE_DIR="${FLIGHTCTL_CACHE_DIR:-/tmp}/$2" \
    python -m flightctl.cli bench --scenario "$3" --controllers "$5" --horizon 25 \
    --repeat 3 --tube-gains paper,infinite-tail,receding --json "$REPO/$OUT/$3-$2-$4.json") \
    >> "$OUT/$3-$2-$4.txt"
  echo "$(uptime)" >> "$OUT/$3-$2-$4.txt"
}
for r in $(seq 1 "$ROUNDS"); do
  for S in track-A aperture; do
    bench "$BEFORE" before "$S" "$r" st-mpc,st-mpc/own-stage
    # the same controllers as before; own-stage with each tube_gains value is after-only
    # (before's bench expanded --tube-gains only for plain st-mpc)
    bench "$AFTER" after "$S" "$r" st-mpc,st-mpc/own-stage
  done
done
