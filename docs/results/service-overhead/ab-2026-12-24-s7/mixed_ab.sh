#!/bin/bash
# One sitting, campaigns paused (capped at 290 s): base and branch, each in the default
# configuration and under SCHED_FIFO 80 (fifo.yaml), interleaved, S seconds each:
#   BASE=/tmp/s7/base BRANCH=/work/wt/s7-link S=12 bash mixed_ab.sh OUT_DIR
out=$(realpath -m "${1:?usage: mixed_ab.sh OUT_DIR}")
here=$(cd "$(dirname "$0")" && pwd)
S=${S:-12}
mkdir -p "$out"
. /work/venv/bin/activate
pids=$(cat /work/campaign_pids)
trap 'kill -CONT -- $pids; echo "campaigns resumed $(date -u +%T)" | tee -a "$out/pause.txt"' EXIT
kill -STOP -- $pids
echo "campaigns paused $(date -u +%T)" | tee "$out/pause.txt"
timeout 290 bash -c '
for cfg in default fifo default fifo; do
  for side in base branch; do
    if [ $side = base ]; then T='"$BASE"'; else T='"$BRANCH"'; fi
    n=$(ls "'"$out"'" | grep -c "^bench_${side}_${cfg}")
    f="'"$out"'/bench_${side}_${cfg}_$((n + 1)).txt"
    extra=""; [ $cfg = fifo ] && extra="--service-config '"$here"'/fifo.yaml"
    uptime > "$f"
    (cd "$T" && PYTHONPATH="$T" FLIGHTCTL_CACHE_DIR=/work/cache/s7-link \
      flightctl bench --service-overhead '"$S"' $extra) >> "$f" 2>&1
    uptime >> "$f"
    grep -E "overhead ms|receive-to-send|controller ms" "$f" | sed "s/^/$side $cfg /"
  done
done'
