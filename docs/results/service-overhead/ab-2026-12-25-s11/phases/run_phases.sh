#!/bin/bash
# ph.sh TAG CONFIG(optional): instrumented base bench 20 s, campaign paused
tag=$1; cfg=$2; out=/tmp/s11ph
. /work/venv/bin/activate
trap 'kill -CONT -- $(cat /work/campaign_pids)' EXIT
kill -STOP -- $(cat /work/campaign_pids)
f=$out/ph_${tag}.txt; uptime > $f
(cd ${TREE:-/tmp/s11-ph-base} && S10_PHASES=$out/ph_${tag}.json PYTHONPATH=${TREE:-/tmp/s11-ph-base} FLIGHTCTL_CACHE_DIR=${CACHE:-/work/cache/s11-link-base} timeout 150 flightctl bench --service-overhead 20 ${cfg:+--service-config $cfg}) >> $f 2>&1
uptime >> $f
