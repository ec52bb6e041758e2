#!/bin/bash
# run_phases.sh OUT TAG S TREE CACHE: the instrumented bench of one scratch tree, campaign paused
out=$1; tag=$2; S=${3:-20}; T=$4; C=$5; mkdir -p $out
. /work/venv/bin/activate
trap 'kill -CONT -- $(cat /work/campaign_pids)' EXIT
kill -STOP -- $(cat /work/campaign_pids)
f=$out/ph_${tag}.txt; uptime > $f
(cd $T && S10_PHASES=$out/ph_${tag}.json PYTHONPATH=$T FLIGHTCTL_CACHE_DIR=$C timeout 150 flightctl bench --service-overhead $S) >> $f 2>&1
uptime >> $f
