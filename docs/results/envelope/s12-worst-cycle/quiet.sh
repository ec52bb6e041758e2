#!/bin/bash
# One quiet sitting (<= 5 min): the campaign and this session's own background runs paused
# (always resumed by the trap), CPU of whole flights recorded by cycles.py.
# Usage: bash quiet.sh NAME TREE CACHE JOBFILE      (JOBFILE: lines "SCENARIO KINDS DPS SETS...")
NAME=$1; TREE=$2; CACHE=$3; JOBS=$4
HERE=$(cd "$(dirname "$0")" && pwd)
OWN=${OWN_PGIDS:-}
resume() { kill -CONT -- $(cat /work/campaign_pids); for g in $OWN; do kill -CONT -- -$g; done; }
trap resume EXIT
kill -STOP -- $(cat /work/campaign_pids)
for g in $OWN; do kill -STOP -- -$g; done
. /work/venv/bin/activate
export PYTHONPATH=$TREE FLIGHTCTL_CACHE_DIR=$CACHE OPENBLAS_NUM_THREADS=1
start=$(date +%s)
echo "$(date +%T) $NAME paused; $(uptime)" >> "$HERE/data/loads.txt"
while read -r line; do
  [ -z "$line" ] && continue
  if [ $(( $(date +%s) - start )) -gt 240 ]; then echo "$(date +%T) $NAME skipped (time): $line" >> "$HERE/data/loads.txt"; continue; fi
  (cd "$TREE" && timeout $(( 290 - ($(date +%s) - start) )) python "$HERE/cycles.py" $line) >> "$HERE/data/quiet-$NAME.jsonl"
  echo "$(date +%T) $NAME done: $line; $(uptime)" >> "$HERE/data/loads.txt"
done < "$JOBS"
echo "$(date +%T) $NAME resumed" >> "$HERE/data/loads.txt"
