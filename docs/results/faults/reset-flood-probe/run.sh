#!/bin/sh
# Two processes + the probe: track-A; the probe starts 0.5 s after the service has armed
# (until the ninth session: 4 s after the SITL, which missed the flight on some loads).
# Usage: sh run.sh [OUT [DURATION_S [RATE_HZ [COMPONENT]]]] (default: this folder, 1 s at
# 100 Hz from 1/197). Outputs into OUT.
D=$(dirname "$0")
OUT=${1:-$D}
mkdir -p "$OUT"
rm -f "$OUT/serve.jsonl"
flightctl sitl --scenario track-A --with-serve --log "$OUT/plant.jsonl" \
  --serve-log "$OUT/serve.jsonl" --json "$OUT/outcome.json" > "$OUT/sitl_out.txt" 2>&1 &
P=$!
i=0
until grep -q '"armed": true' "$OUT/serve.jsonl" 2>/dev/null || [ $i -ge 600 ]; do
  sleep 0.1; i=$((i + 1))
done
sleep 0.5
python "$D/probe_reset_flood.py" 14540 "${2:-1.0}" "${3:-100}" "${4:-197}" > "$OUT/probe_out.txt" 2>&1
wait $P
echo "sitl rc=$?" >> "$OUT/sitl_out.txt"
