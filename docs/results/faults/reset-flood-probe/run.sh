#!/bin/sh
# Two processes + the probe: track-A, the probe starts 4 s after the SITL (about 3 s into
# the flight, after the service's start-up). Usage: sh run.sh [OUT [DURATION_S [RATE_HZ]]]
# (default: this folder, 1 s at 100 Hz). Outputs into OUT.
D=$(dirname "$0")
OUT=${1:-$D}
mkdir -p "$OUT"
flightctl sitl --scenario track-A --with-serve --log "$OUT/plant.jsonl" \
  --serve-log "$OUT/serve.jsonl" --json "$OUT/outcome.json" > "$OUT/sitl_out.txt" 2>&1 &
P=$!
sleep 4
python "$D/probe_reset_flood.py" 14540 "${2:-1.0}" "${3:-100}" > "$OUT/probe_out.txt" 2>&1
wait $P
echo "sitl rc=$?" >> "$OUT/sitl_out.txt"
