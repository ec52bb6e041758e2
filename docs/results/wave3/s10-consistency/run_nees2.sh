#!/bin/sh
# Second pass: innovation_std at the sim's long-run one-step model error (RMS x
# sqrt((1 + rho) / (1 - rho)), rho the lag-1 autocorrelation, track-A pass 1) and a third of it
OUT=${1:-nees.jsonl}
H=$(dirname "$0")
LR='{"estimation.innovation_std": [6e-9, 3.3e-7, 3e-9, 7e-9]}'
LR3='{"estimation.innovation_std": [2e-9, 1.1e-7, 1e-9, 2.3e-9]}'
for sc in track-A track-B; do
  nice -n 5 python "$H/nees_closed_loop.py" "$OUT" $sc st-mpc prior:20:1 "$LR"
  nice -n 5 python "$H/nees_closed_loop.py" "$OUT" $sc st-mpc prior:20:1 "$LR3"
done
