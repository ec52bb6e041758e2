#!/bin/bash
# run.sh TAG [CONFIG]: base bench 20 s with perf sched events recorded system-wide for 12 s mid-flight
tag=$1; cfg=$2; out=/tmp/s11sched
. /work/venv/bin/activate
trap 'kill -CONT -- $(cat /work/campaign_pids)' EXIT
kill -STOP -- $(cat /work/campaign_pids)
f=$out/$tag.txt; uptime > $f
(cd /tmp/s11-link-base && PYTHONPATH=/tmp/s11-link-base FLIGHTCTL_CACHE_DIR=/work/cache/s11-link-base timeout 150 flightctl bench --service-overhead 20 ${cfg:+--service-config $cfg} --json $out/$tag.json) >> $f 2>&1 &
b=$!
sleep 14
ps -eLo pid,tid,cls,rtprio,psr,comm,args | grep -E 'serve|sitl' | grep -v grep > $out/$tag.ps
perf record -q -o $out/$tag.perf -e sched:sched_switch -e sched:sched_wakeup -e sched:sched_migrate_task -a -- sleep 8 >/dev/null 2>&1
wait $b
uptime >> $f
