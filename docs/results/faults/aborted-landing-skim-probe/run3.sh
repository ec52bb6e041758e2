#!/bin/sh
# Three flights of probe.py after track-A's mission (12 s) is over, the vehicle holding at
# 1 m: NAV_LAND, the abort 2.9 s later, the dash DASH_S (default 10) s long.
# Usage (cwd = the tree): sh run3.sh OUT_PARENT [DASH_S]
HERE=$(dirname "$0")
for n in 1 2 3; do
  uptime >> "$1/load.txt"
  DURATION_S=40 PROBE_AFTER_S=12.5 sh docs/results/faults/with_probe.sh "$1/f$n" \
    "$HERE/probe.py" 14540 2.9 0.35 "${2:-10}"
  python "$HERE/judge.py" "$1/f$n" | tee -a "$1/judge_all.txt"
done
