#!/bin/sh
# Screening: the five points of full-s9, four controllers, first_sample_feedback off / weight / model
# sh screen5.sh TREE OUT.jsonl [extra JSON settings merged]
TREE=$1; OUT=$2; EXTRA=${3:-"{}"}
PTS='[[0.04,0.04,0.02,0.1],[0.0,-0.04,0.0,-0.1],[0.04,0.0,0.02,0.1],[0.04,0.0,0.0,0.1],[0.04,0.02,0.0,0.1]]'
S9=/work/wt/s12-trackb/docs/results/wave3/full-s9/screen.py
cd $TREE
for mode in ${MODES:-off weight model}; do
  for kind in ${KINDS:-st-mpc zoro st-mpc-lqr mpc}; do
    ov=$(python -c "import json,sys; d={'estimation.enabled': True}; d.update(json.loads(sys.argv[2])); m=sys.argv[1]; d.update({} if m=='base' else {'estimation.first_sample_feedback': m}); print(json.dumps(d))" $mode "$EXTRA")
    PYTHONPATH=$TREE python $S9 track-B $kind "$PTS" "$ov" >> $OUT
  done
done
echo "done $(date -u) $(uptime)" >> $OUT.log
