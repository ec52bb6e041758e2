#!/bin/bash
# Interleaved A/B of `flightctl bench --service-overhead S` (default 60), PAIRS pairs, base
# first in odd pairs and branch first in even ones (the ninth session's ab60.sh ran base first
# always); each pair in its own pause of the background campaign (SIGSTOP to its
# process group, SIGCONT on any exit, the pair capped at 295 s), RESUME_S seconds resumed
# between pauses. CONFIG: another service configuration (e.g. fifo.yaml).
#   BASE=/tmp/s10-link-base BRANCH=/tmp/s10-link-c1 PAIRS=3 bash ab60.sh OUT_DIR
# Each side runs with PYTHONPATH at its own tree (a `git archive`) and its own
# FLIGHTCTL_CACHE_DIR (BASE_CACHE, BRANCH_CACHE). Per run: `uptime` before and after, the
# bench's text report (bench_SIDE_i.txt) and its JSON.
out=$(realpath -m "${1:?usage: ab60.sh OUT_DIR}")
S=${S:-60}; PAIRS=${PAIRS:-3}; CONFIG=${CONFIG:-}; RESUME_S=${RESUME_S:-20}
BASE_CACHE=${BASE_CACHE:-/work/cache/s10-link-base}; BRANCH_CACHE=${BRANCH_CACHE:-/work/cache/s10-link}
mkdir -p "$out"
. /work/venv/bin/activate
export out S CONFIG BASE BRANCH BASE_CACHE BRANCH_CACHE
for i in $(seq 1 "$PAIRS"); do
  export i
  (
    pids=$(cat /work/campaign_pids)
    trap 'kill -CONT -- $pids; echo "pair $i: campaign resumed $(date -u +%T)" >> "$out/pause.txt"' EXIT
    kill -STOP -- $pids
    echo "pair $i: campaign paused $(date -u +%T)" >> "$out/pause.txt"
    timeout 295 bash -c '
    if [ $((i % 2)) = 0 ]; then sides="branch base"; else sides="base branch"; fi
    for side in $sides; do
      if [ $side = base ]; then T=$BASE; C=$BASE_CACHE; else T=$BRANCH; C=$BRANCH_CACHE; fi
      f="$out/bench_${side}_$i.txt"
      uptime > "$f"
      (cd "$T" && PYTHONPATH="$T" FLIGHTCTL_CACHE_DIR="$C" \
        flightctl bench --service-overhead $S ${CONFIG:+--service-config $CONFIG} \
        --json "$out/bench_${side}_$i.json") >> "$f" 2>&1
      uptime >> "$f"
    done'
  )
  sleep "$RESUME_S"
done
echo "done $(date -u +%T)" >> "$out/pause.txt"
