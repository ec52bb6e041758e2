#!/bin/bash
# pinned.sh OUT PAIRS: base under SCHED_FIFO 80 as usual (fifo.yaml) against the same with
# the service on CPU 1 (fifo_cpu1.yaml: realtime.cpu_affinity [1]) and the bench, hence the
# SITL it starts, on CPU 0 (taskset -c 0): is the SITL sharing the service's core what
# makes the FIFO overhead higher on a quiet machine? Each pair in one pause of the campaign.
out=$(realpath -m "$1"); PAIRS=${2:-2}; here=$(dirname "$(realpath "$0")")
T=${BASE:-/tmp/s11-link-base}; C=${BASE_CACHE:-/work/cache/s11-link-base}; S=${S:-60}
mkdir -p "$out"; . /work/venv/bin/activate
for i in $(seq 1 "$PAIRS"); do
  (
    pids=$(cat /work/campaign_pids)
    trap 'kill -CONT -- $pids' EXIT
    kill -STOP -- $pids
    for v in fifo pinned; do
      f="$out/bench_${v}_$i.txt"; uptime > "$f"
      if [ $v = fifo ]; then
        (cd $T && PYTHONPATH=$T FLIGHTCTL_CACHE_DIR=$C timeout 140 flightctl bench --service-overhead $S --service-config $here/../fifo.yaml --json "$out/bench_${v}_$i.json") >> "$f" 2>&1
      else
        (cd $T && PYTHONPATH=$T FLIGHTCTL_CACHE_DIR=$C timeout 140 taskset -c 0 flightctl bench --service-overhead $S --service-config $here/fifo_cpu1.yaml --json "$out/bench_${v}_$i.json") >> "$f" 2>&1
      fi
      uptime >> "$f"
    done
  )
  sleep 20
done
