#!/bin/bash
# The 20-flight NEES figures of s11-start with this tree's defaults (variant '{}'), track-B
# and track-A, niced, appended as they finish; then compact. s11-start's own files are the
# opt-in K = 5 reference (nees_B_short5 / nees_A_short5) and the base (nees_B_base / A).
cd /work/wt/s12-start && . /work/venv/bin/activate
export PYTHONPATH=$PWD FLIGHTCTL_CACHE_DIR=/work/cache/s12-start
D=docs/results/wave3/s12-start; S=docs/results/wave3/s11-start; N='[0.002, 0.01, 0.001, 0.01]'
for sc in B A; do
  nice -n 10 python $S/nees_short.py /tmp/s12-nees_${sc}_default.jsonl track-$sc st-mpc prior:20:1 '{}' "$N"
  python $S/compact.py /tmp/s12-nees_${sc}_default.jsonl > $D/nees_${sc}_default.compact.jsonl
done
echo done $(date -u)
