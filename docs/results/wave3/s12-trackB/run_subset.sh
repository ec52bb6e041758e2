#!/bin/sh
# The 31-point track-B subset of full-s9 (trackB_subset_points.json), four controllers,
# with estimation and the settings JSON given: one JSON line per point (ab_subset.py).
# sh run_subset.sh TREE OUT.jsonl SETTINGS_JSON [SCENARIO] [POINTS.json]
TREE=$1; OUT=$2; SET=$3; SC=${4:-track-B}
PTS=${5:-/work/wt/s12-trackb/docs/results/wave3/full-s9/trackB_subset_points.json}
AB=/work/wt/s12-trackb/docs/results/wave3/full-s9/ab_subset.py
cd $TREE
echo "start $(date -u) $(uptime) $SC $SET" >> $OUT.log
for kind in ${KINDS:-st-mpc st-mpc-lqr zoro mpc}; do
  PYTHONPATH=$TREE python $AB $SC $kind $PTS "$SET" >> $OUT
done
echo "done $(date -u) $(uptime)" >> $OUT.log
