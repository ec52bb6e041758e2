#!/bin/sh
# Two processes + the probe: track-A; the probe starts 1 s after the service has armed.
# Usage: sh run.sh OUT [DURATION_S [ROLL_DEG|none [CLIMB_M_S|none]]]. Judge: python ../reset-flood-probe/judge.py OUT
D=$(dirname "$0")
OUT=${1:?usage: run.sh OUT [DROP_S]}
mkdir -p "$OUT"
rm -f "$OUT/serve.jsonl"
flightctl sitl --scenario track-A --with-serve ${LOCKSTEP:+--lockstep} --log "$OUT/plant.jsonl" \
  --serve-log "$OUT/serve.jsonl" --json "$OUT/outcome.json" > "$OUT/sitl_out.txt" 2>&1 &
P=$!
i=0
until grep -q '"armed": true' "$OUT/serve.jsonl" 2>/dev/null || [ $i -ge 600 ]; do
  sleep 0.1; i=$((i + 1))
done
sleep 1.0
python "$D/probe.py" 14540 "${2:-2.0}" "${3:-40}" "${4:-none}" > "$OUT/probe_out.txt" 2>&1
wait $P
echo "sitl rc=$?" >> "$OUT/sitl_out.txt"
