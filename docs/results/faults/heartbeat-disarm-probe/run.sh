#!/bin/sh
# The probe 1 s after the service has armed. Usage: [LOCKSTEP=1] sh run.sh OUT [DROP_S].
# Judge: python ../reset-flood-probe/judge.py OUT
D=$(dirname "$0")
PROBE_AFTER_S=1.0 exec sh "$D/../with_probe.sh" "${1:?usage: run.sh OUT [DROP_S]}" \
  "$D/probe.py" 14540 "${2:-0.06}"
