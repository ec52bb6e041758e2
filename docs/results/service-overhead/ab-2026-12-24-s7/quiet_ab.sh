#!/bin/bash
# Interleaved A/B of `flightctl bench --service-overhead S` (default config), base then
# branch, ROUNDS times, with the background campaigns paused (SIGSTOP to their process
# group, SIGCONT on any exit; the whole loop capped at 290 s):
#   BASE=/tmp/s7/base BRANCH=/work/wt/s7-link S=25 ROUNDS=2 bash quiet_ab.sh OUT_DIR
# BASE is the branch point from `git archive 0cc8074`; each side runs with PYTHONPATH at
# its own tree (the venv is editable from /work/main, PYTHONPATH decides what is imported).
out=$(realpath -m "${1:?usage: quiet_ab.sh OUT_DIR}")
S=${S:-25}; ROUNDS=${ROUNDS:-2}; CONFIG=${CONFIG:-}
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
    f="'"$out"'/bench_${side}_$i.txt"
    uptime > "$f"
    (cd "$T" && PYTHONPATH="$T" FLIGHTCTL_CACHE_DIR=/work/cache/s7-link \
      flightctl bench --service-overhead '"$S"' ${CONFIG:+--service-config $CONFIG}) >> "$f" 2>&1
    uptime >> "$f"
    grep -E "overhead|receive-to-send|cycle work|controller ms" "$f" | sed "s/^/$side $i /"
  done
done'
