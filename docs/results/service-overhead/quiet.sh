#!/bin/bash
# Issue 10's service figures in one command, for a quiet machine (nothing else running):
#   bash docs/results/service-overhead/quiet.sh OUT_DIR
# 1. the receive path alone (docs/results/service-overhead/receive_path.py);
# 2. `flightctl bench --service-overhead 60`: cycle work, controller, overhead, receive-to-send,
#    skipped periods, with the timer probe at the same rate;
# 3. the fuzz mix (docs/results/service-fuzz/fuzz.py, 60 s at 500 datagrams/s): worst cycle
#    against the median, skipped periods against the timer probe, qp over budget.
# Targets (issue 10): overhead <= 0.3 ms beyond the controller, receive-to-send p99 <= 2 ms,
# under the fuzz mix worst cycle <= 3x median and no skipped periods beyond the probe's.
set -e
out=${1:?usage: quiet.sh OUT_DIR}
here=$(cd "$(dirname "$0")/../../.." && pwd)
mkdir -p "$out"
uptime | tee "$out/load_start.txt"
python "$here/docs/results/service-overhead/receive_path.py" 3000 | tee "$out/receive_path.json"
flightctl bench --service-overhead 60 | tee "$out/service_overhead.txt"
python "$here/docs/results/service-fuzz/fuzz.py" 60 "$out/fuzz" | tee "$out/fuzz.json"
uptime | tee "$out/load_end.txt"
