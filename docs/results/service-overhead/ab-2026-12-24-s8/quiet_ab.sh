#!/bin/bash
# Interleaved A/B of `flightctl bench --service-overhead S` (CONFIG: another service
# configuration), base then branch, ROUNDS times, the background campaigns paused (SIGSTOP
# to their process group, SIGCONT on any exit; the whole loop capped at 290 s):
#   BASE=/tmp/s8-link-base BRANCH=/tmp/s8-link-c1 S=10 ROUNDS=4 bash quiet_ab.sh OUT_DIR
# BASE is `git archive 9c3599e`, BRANCH a `git archive` of the commit measured (so that
# edits in the worktree cannot change a running A/B); each side runs with PYTHONPATH at
# its own tree and its own FLIGHTCTL_CACHE_DIR (BASE_CACHE, BRANCH_CACHE). Per run: the
# bench's text report with `uptime` before and after (bench_SIDE_i.txt) and its JSON.
out=$(realpath -m "${1:?usage: quiet_ab.sh OUT_DIR}")
S=${S:-10}; ROUNDS=${ROUNDS:-4}; CONFIG=${CONFIG:-}
BASE_CACHE=${BASE_CACHE:-/tmp/s8-link-base-cache}; BRANCH_CACHE=${BRANCH_CACHE:-/work/cache/s8-link}
mkdir -p "$out"
. /work/venv/bin/activate
pids=$(cat /work/campaign_pids)
trap 'kill -CONT -- $pids; echo "campaigns resumed $(date -u +%T)" | tee -a "$out/pause.txt"' EXIT
kill -STOP -- $pids
echo "campaigns paused $(date -u +%T)" | tee "$out/pause.txt"
export out S ROUNDS CONFIG BASE BRANCH BASE_CACHE BRANCH_CACHE
timeout 290 bash -c '
for i in $(seq 1 $ROUNDS); do
  for side in base branch; do
    if [ $side = base ]; then T=$BASE; C=$BASE_CACHE; else T=$BRANCH; C=$BRANCH_CACHE; fi
    f="$out/bench_${side}_$i.txt"
    uptime > "$f"
    (cd "$T" && PYTHONPATH="$T" FLIGHTCTL_CACHE_DIR="$C" \
      flightctl bench --service-overhead $S ${CONFIG:+--service-config $CONFIG} \
      --json "$out/bench_${side}_$i.json") >> "$f" 2>&1
    uptime >> "$f"
    grep -E "overhead|receive-to-send|controller ms|timer probe" "$f" | sed "s/^/$side $i /"
  done
done'
