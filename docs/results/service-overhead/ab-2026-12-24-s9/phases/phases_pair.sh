#!/bin/bash
# phases_pair.sh OUT TAG S: instrumented bench (scratch copies), base then branch, paused
# the scratch copies: a copy of each tree, then `python instrument.py COPY` (this folder)
out=$1; tag=$2; S=${3:-12}; mkdir -p $out
. /work/venv/bin/activate
trap 'kill -CONT -- $(cat /work/campaign_pids)' EXIT
kill -STOP -- $(cat /work/campaign_pids)
for side in base branch; do
  if [ $side = base ]; then T=/tmp/s9-scratch-base; C=/tmp/s9-link-base-cache; else T=/tmp/s9-scratch; C=/work/cache/s9-link; fi
  f=$out/ph_${tag}_$side.txt; uptime > $f
  (cd $T && S9_PHASES=$out/ph_${tag}_$side.json PYTHONPATH=$T FLIGHTCTL_CACHE_DIR=$C timeout 150 flightctl bench --service-overhead $S) >> $f 2>&1
  uptime >> $f
done
