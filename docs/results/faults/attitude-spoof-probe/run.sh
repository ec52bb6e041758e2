#!/bin/sh
# The probe 1 s after the service has armed. Usage: [LOCKSTEP=1] sh run.sh OUT [DURATION_S
# [ROLL_DEG|none [CLIMB_M_S|none]]]. Judge: python ../reset-flood-probe/judge.py OUT
D=$(dirname "$0")
PROBE_AFTER_S=1.0 exec sh "$D/../with_probe.sh" "${1:?usage: run.sh OUT ...}" \
  "$D/probe.py" 14540 "${2:-2.0}" "${3:-40}" "${4:-none}"
