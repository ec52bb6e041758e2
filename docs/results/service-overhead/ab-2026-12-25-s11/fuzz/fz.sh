#!/bin/bash
# fz.sh TAG TREE CACHE [FUZZ_REALTIME json]: the fuzz mix 60 s, campaign paused, log kept
tag=$1; T=$2; C=$3; RT=${4:-{\}}
. /work/venv/bin/activate
trap 'kill -CONT -- $(cat /work/campaign_pids)' EXIT
kill -STOP -- $(cat /work/campaign_pids)
f=/tmp/s11fz/$tag.txt; uptime > $f
(cd $T && PYTHONPATH=$T FLIGHTCTL_CACHE_DIR=$C FUZZ_KEEP_LOG=1 FUZZ_REALTIME="$RT" timeout 280 python docs/results/service-fuzz/fuzz.py 60 /tmp/s11fz/$tag) >> $f 2>&1
uptime >> $f
