#!/bin/bash
# The 20-flight NEES figures of s11-start with this tree's short start (opt-in settings),
# track-B and track-A, appended as they finish; then compact. s11-start's own files are the
# reference: e4c643f's code for the same settings (nees_B_short5 / nees_A_short5) and the
# filter alone (nees_B_base / nees_A_base).
cd /work/wt/s12-start && . /work/venv/bin/activate
export PYTHONPATH=$PWD FLIGHTCTL_CACHE_DIR=/work/cache/s12-start
D=docs/results/wave3/s12-start; S=docs/results/wave3/s11-start; N='[0.002, 0.01, 0.001, 0.01]'
V='{"estimation.mhe_start_samples": 5, "estimation.mhe_cycle_steps": 2}'
for sc in B A; do
  python $S/nees_short.py /tmp/s12-nees_${sc}_k5.jsonl track-$sc st-mpc prior:20:1 "$V" "$N"
  python $S/compact.py /tmp/s12-nees_${sc}_k5.jsonl > $D/nees_${sc}_k5.compact.jsonl
done
python $D/nees_summary.py $S/nees_B_base.compact.jsonl $S/nees_B_short5.compact.jsonl \
  $D/nees_B_k5.compact.jsonl $S/nees_A_base.compact.jsonl $S/nees_A_short5.compact.jsonl \
  $D/nees_A_k5.compact.jsonl > $D/nees_tables.md
