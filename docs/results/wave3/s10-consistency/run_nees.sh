#!/bin/sh
# The closed-loop NEES flights of this folder: sh run_nees.sh OUT.jsonl (appends; niced)
# one line per flight (nees_closed_loop.py); the variants as listed below.
OUT=${1:-nees.jsonl}
H=$(dirname "$0")
MR='{"estimation.innovation_std": [1e-7, 3e-6, 5e-8, 2e-7]}'
NOISE='[0.002, 0.01, 0.001, 0.01]'
for sc in track-A track-B; do
  nice -n 5 python "$H/nees_closed_loop.py" "$OUT" $sc st-mpc prior:20:1 '{}'
  nice -n 5 python "$H/nees_closed_loop.py" "$OUT" $sc st-mpc prior:20:1 "$MR"
  nice -n 5 python "$H/nees_closed_loop.py" "$OUT" $sc st-mpc prior:20:1 '{}' "$NOISE"
done
