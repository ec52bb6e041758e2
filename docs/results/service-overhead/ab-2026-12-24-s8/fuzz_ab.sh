#!/bin/bash
# The fuzz mix (docs/results/service-fuzz/fuzz.py S) on base then branch, the background
# campaigns paused (SIGSTOP, SIGCONT on any exit, capped at 290 s), FUZZ_REALTIME passed on:
#   BASE=/tmp/s8-link-base BRANCH=/tmp/s8-link-c2 S=30 FUZZ_REALTIME='{"sched_fifo_priority": 80}' bash fuzz_ab.sh OUT_DIR
out=$(realpath -m "${1:?usage: fuzz_ab.sh OUT_DIR}")
S=${S:-30}
BASE_CACHE=${BASE_CACHE:-/tmp/s8-link-base-cache}; BRANCH_CACHE=${BRANCH_CACHE:-/work/cache/s8-link}
mkdir -p "$out"
. /work/venv/bin/activate
pids=$(cat /work/campaign_pids)
trap 'kill -CONT -- $pids; echo "campaigns resumed $(date -u +%T)" | tee -a "$out/pause.txt"' EXIT
kill -STOP -- $pids
echo "campaigns paused $(date -u +%T)" | tee "$out/pause.txt"
export out S BASE BRANCH BASE_CACHE BRANCH_CACHE FUZZ_REALTIME
timeout 290 bash -c '
for side in ${SIDES:-base branch}; do
  if [ $side = base ]; then T=$BASE; C=$BASE_CACHE; else T=$BRANCH; C=$BRANCH_CACHE; fi
  mkdir -p "$out/$side"
  uptime > "$out/$side/log.txt"
  (cd "$T" && PYTHONPATH="$T" FLIGHTCTL_CACHE_DIR="$C" \
    python docs/results/service-fuzz/fuzz.py $S "$out/$side") >> "$out/$side/log.txt" 2>&1
  uptime >> "$out/$side/log.txt"
  python -c "
import json; d = json.load(open(\"$out/$side/result.json\"))
print(\"$side\", {k: d[k] for k in (\"cycles_armed\", \"worst_over_median\", \"worst_over_median_not_initialising\", \"cycles_over_3x_median\", \"skipped_periods\", \"qp_over_budget\", \"commands_out_of_range\", \"modes\")}, \"work_ms\", d[\"work_ms\"])"
done'
