#!/bin/bash
# Issue 10's service figures in one command, for a quiet machine (nothing else running):
#   bash docs/results/service-overhead/quiet.sh OUT_DIR
# 1. the receive path alone (docs/results/service-overhead/receive_path.py);
# 2. `flightctl bench --service-overhead 60`: cycle work, controller, overhead, receive-to-send,
#    skipped periods, with the timer probe at the same rate;
# 3. the fuzz mix (docs/results/service-fuzz/fuzz.py, 60 s at 500 datagrams/s): worst cycle
#    against the median, skipped periods against the timer probe, qp over budget.
# 2b. the same bench with the service under SCHED_FIFO (priority 80, as on the NUC): the
#    controller is not preempted by other processes (without it the preparation, which
#    follows the send, was preempted in half the cycles or more: README "sixth session");
# Targets (issue 10): overhead <= 0.3 ms beyond the controller, receive-to-send p99 <= 2 ms,
# under the fuzz mix worst cycle <= 3x median and no skipped periods beyond the probe's.
# QUIET_S (default 60): seconds of each flight and of each timer probe.
set -e
out=${1:?usage: quiet.sh OUT_DIR}
s=${QUIET_S:-60}
here=$(cd "$(dirname "$0")/../../.." && pwd)
mkdir -p "$out"
uptime | tee "$out/load_start.txt"
python "$here/docs/results/service-overhead/receive_path.py" 3000 | tee "$out/receive_path.json"
flightctl bench --service-overhead "$s" | tee "$out/service_overhead.txt"
python - "$here/config/flightctl.yaml" "$out/fifo.yaml" <<'PY'
import sys, yaml
cfg = yaml.safe_load(open(sys.argv[1]))
cfg["realtime"]["sched_fifo_priority"] = 80
yaml.safe_dump(cfg, open(sys.argv[2], "w"))
PY
flightctl bench --service-overhead "$s" --service-config "$out/fifo.yaml" \
    | tee "$out/service_overhead_fifo.txt"
python "$here/docs/results/service-fuzz/fuzz.py" "$s" "$out/fuzz" | tee "$out/fuzz.json"
uptime | tee "$out/load_end.txt"
# the figures the targets name, in one place
python - "$out" <<'PY' | tee "$out/targets.txt"
import json, re, sys
out = sys.argv[1]
fuzz = json.load(open(f"{out}/fuzz.json"))
print("targets (issue 10) against this run:")
for name, title in (("service_overhead", "the default configuration (no SCHED_FIFO)"),
                    ("service_overhead_fifo", "SCHED_FIFO 80, as on the NUC")):
    text = open(f"{out}/{name}.txt").read()
    def line(key):
        return next((l.strip() for l in text.splitlines() if l.strip().startswith(key)), "?")
    print(f" {title}: {line('service:')}")
    print("  overhead <= 0.3 ms beyond the controller:", line("service overhead ms"))
    print("  controller (feedback + preparation):     ", line("controller ms"))
    print("  receive-to-send p99 <= 2 ms:            ", line("receive-to-send ms"))
    print("  timer probe:                             ", line("timer probe"))
    print("  skipped periods (bench):                 ", line("skipped periods"))
probe = fuzz.get("timer_probe_50hz", {})
print(f"  fuzz worst/median <= 3: {fuzz['worst_over_median']:.2f} "
      f"(cycles that do not initialise the controller: "
      f"{fuzz.get('worst_over_median_not_initialising', float('nan')):.2f}); "
      f"skipped periods {fuzz['skipped_periods']} (timer probe: {probe.get('sleep', {}).get('over_20pct_period', '?')} periods late by > 20 %); "
      f"qp over budget {fuzz['qp_over_budget']}; "
      f"commands out of range {fuzz['commands_out_of_range']}")
PY
