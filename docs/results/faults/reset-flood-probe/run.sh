#!/bin/sh
# The probe 0.5 s after the service has armed (until the ninth session: 4 s after the SITL,
# which missed the flight on some loads). Usage: sh run.sh [OUT [DURATION_S [RATE_HZ
# [COMPONENT]]]] (default: this folder, 1 s at 100 Hz from 1/197).
D=$(dirname "$0")
PROBE_AFTER_S=0.5 exec sh "$D/../with_probe.sh" "${1:-$D}" "$D/probe_reset_flood.py" 14540 \
  "${2:-1.0}" "${3:-100}" "${4:-197}"
