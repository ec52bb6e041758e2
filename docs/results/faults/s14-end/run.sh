#!/bin/sh
# The three two-process fault flights of every session's end (track-A, st-mpc, the service's
# defaults), judged on the plant from 3 s (the fault) on. Usage (cwd = the tree): sh run.sh OUT
HERE=$(dirname "$0")
OUT=$1
mkdir -p "$OUT"
fly() {   # name, sitl's fault arguments
  name=$1; shift
  uptime > "$OUT/$name.load"
  flightctl sitl --scenario track-A --with-serve "$@" --log "$OUT/$name.plant.jsonl" \
    > "$OUT/$name.sitl.txt" 2>&1
  python "$HERE/judge_fault.py" "$OUT/$name.plant.jsonl" 3 | sed "s/^/$name /" | tee -a "$OUT/judged.txt"
}
fly stop --fault stop:3:100
fly blackout --fault blackout:3:0.4
fly kill --kill-serve-at 3
