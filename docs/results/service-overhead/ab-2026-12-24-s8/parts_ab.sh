#!/bin/bash
# Interleaved A/B of ./bench_parts.py S (the bench's overhead per part, wall time; the same
# script for both sides, each side's code by PYTHONPATH), base then branch, ROUNDS times,
# campaigns paused (SIGCONT on any exit; capped at 290 s):
#   BASE=/tmp/s8-link-base BRANCH=/tmp/s8-link-c2 S=12 ROUNDS=2 bash parts_ab.sh OUT_DIR
here=$(dirname "$(realpath "$0")")
out=$(realpath -m "${1:?usage: parts_ab.sh OUT_DIR}")
S=${S:-12}; ROUNDS=${ROUNDS:-2}
BASE_CACHE=${BASE_CACHE:-/tmp/s8-link-base-cache}; BRANCH_CACHE=${BRANCH_CACHE:-/work/cache/s8-link}
mkdir -p "$out"
. /work/venv/bin/activate
pids=$(cat /work/campaign_pids)
trap 'kill -CONT -- $pids; echo "campaigns resumed $(date -u +%T)" | tee -a "$out/pause.txt"' EXIT
kill -STOP -- $pids
echo "campaigns paused $(date -u +%T)" | tee "$out/pause.txt"
export here out S ROUNDS BASE BRANCH BASE_CACHE BRANCH_CACHE
timeout 290 bash -c '
for i in $(seq 1 $ROUNDS); do
  for side in base branch; do
    if [ $side = base ]; then T=$BASE; C=$BASE_CACHE; else T=$BRANCH; C=$BRANCH_CACHE; fi
    f="$out/parts_${side}_$i"
    uptime > "$f.txt"
    (cd "$T" && PYTHONPATH="$T" FLIGHTCTL_CACHE_DIR="$C" \
      python "$here/bench_parts.py" $S "$f.json") >> "$f.txt" 2>&1
    rm -f "$f.json.cycles.json"
    uptime >> "$f.txt"
    grep -E "service overhead|receive-to-send|controller ms" "$f.txt" | sed "s/^/$side $i /"
  done
done'
