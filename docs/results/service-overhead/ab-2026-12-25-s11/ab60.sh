#!/bin/bash
# Interleaved A/B of `flightctl bench --service-overhead S` (default 60), the tenth
# session's ab60.sh with both configurations in each pair: per pair one pause of the
# background campaign (SIGSTOP to its process groups, SIGCONT on any exit, capped at 295 s)
# for base and branch in the default configuration, then RESUME_S seconds resumed, then
# one pause for base and branch under CONFIG (fifo.yaml: SCHED_FIFO 80). Odd pairs base
# first, even pairs branch first.
#   BASE=/tmp/s11-link-base BRANCH=/tmp/s11-c1 PAIRS=3 bash ab60.sh OUT_DIR
# Each side runs with PYTHONPATH at its own tree (a `git archive`) and its own
# FLIGHTCTL_CACHE_DIR. Per run: `uptime` before and after, the bench's report
# (bench_CONF_SIDE_i.txt) and its JSON.
out=$(realpath -m "${1:?usage: ab60.sh OUT_DIR}")
S=${S:-60}; PAIRS=${PAIRS:-3}; CONFIG=${CONFIG:-$(dirname "$(realpath "$0")")/fifo.yaml}
RESUME_S=${RESUME_S:-20}
BASE_CACHE=${BASE_CACHE:-/work/cache/s11-link-base}; BRANCH_CACHE=${BRANCH_CACHE:-/work/cache/s11-link-c}
mkdir -p "$out"
. /work/venv/bin/activate
export out S BASE BRANCH BASE_CACHE BRANCH_CACHE
for i in $(seq 1 "$PAIRS"); do
  for conf in default fifo; do
    export i conf
    if [ $conf = fifo ]; then export CFG=$CONFIG; else export CFG=; fi
    (
      pids=$(cat /work/campaign_pids)
      trap 'kill -CONT -- $pids; echo "pair $i $conf: campaign resumed $(date -u +%T)" >> "$out/pause.txt"' EXIT
      kill -STOP -- $pids
      echo "pair $i $conf: campaign paused $(date -u +%T)" >> "$out/pause.txt"
      timeout 295 bash -c '
      if [ $((i % 2)) = 0 ]; then sides="branch base"; else sides="base branch"; fi
      for side in $sides; do
        if [ $side = base ]; then T=$BASE; C=$BASE_CACHE; else T=$BRANCH; C=$BRANCH_CACHE; fi
        f="$out/bench_${conf}_${side}_$i.txt"
        uptime > "$f"
        (cd "$T" && PYTHONPATH="$T" FLIGHTCTL_CACHE_DIR="$C" \
          flightctl bench --service-overhead $S ${CFG:+--service-config $CFG} \
          --json "$out/bench_${conf}_${side}_$i.json") >> "$f" 2>&1
        uptime >> "$f"
      done'
    )
    sleep "$RESUME_S"
  done
done
echo "done $(date -u +%T)" >> "$out/pause.txt"
