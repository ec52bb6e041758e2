#!/bin/bash
# Interleaved A/B of `bench_parts.py S` (the bench's overhead per part, wall time), base
# then branch, ROUNDS times, campaigns paused (SIGCONT on any exit; capped at 290 s):
#   BASE=/tmp/s7/base BRANCH=/work/wt/s7-link S=12 ROUNDS=3 bash quiet_parts_ab.sh OUT_DIR
out=$(realpath -m "${1:?usage: quiet_parts_ab.sh OUT_DIR}")
S=${S:-12}; ROUNDS=${ROUNDS:-3}
mkdir -p "$out"
. /work/venv/bin/activate
pids=$(cat /work/campaign_pids)
trap 'kill -CONT -- $pids; echo "campaigns resumed $(date -u +%T)" | tee -a "$out/pause.txt"' EXIT
kill -STOP -- $pids
echo "campaigns paused $(date -u +%T)" | tee "$out/pause.txt"
timeout 290 bash -c '
for i in $(seq 1 '"$ROUNDS"'); do
  for side in base branch; do
    if [ $side = base ]; then T='"$BASE"'; else T='"$BRANCH"'; fi
    f="'"$out"'/parts_${side}_$i"
    uptime > "$f.txt"
    (cd "$T" && PYTHONPATH="$T" FLIGHTCTL_CACHE_DIR=/work/cache/s7-link \
      python docs/results/service-overhead/bench_parts.py '"$S"' "$f.json") >> "$f.txt" 2>&1
    rm -f "$f.json.cycles.json"
    uptime >> "$f.txt"
    grep -E "service overhead|receive-to-send" "$f.txt" | sed "s/^/$side $i /"
  done
done'
