#!/bin/sh
# Two processes and a probe: `flightctl sitl --scenario track-A --with-serve` (LOCKSTEP=1:
# also --lockstep; DURATION_S: --duration), the probe started PROBE_AFTER_S (default 0.5) s
# after the service armed.
# Usage: sh with_probe.sh OUT PROBE.py [PROBE ARGS...]; plant.jsonl, serve.jsonl,
# outcome.json, sitl_out.txt and probe_out.txt into OUT. Judge: reset-flood-probe/judge.py OUT
OUT=${1:?usage: with_probe.sh OUT PROBE.py [ARGS...]}
PROBE=${2:?usage: with_probe.sh OUT PROBE.py [ARGS...]}
shift 2
mkdir -p "$OUT"
rm -f "$OUT/serve.jsonl"
flightctl sitl --scenario track-A --with-serve ${LOCKSTEP:+--lockstep} ${DURATION_S:+--duration $DURATION_S} --log "$OUT/plant.jsonl" \
  --serve-log "$OUT/serve.jsonl" --json "$OUT/outcome.json" > "$OUT/sitl_out.txt" 2>&1 &
P=$!
i=0
until grep -q '"armed": true' "$OUT/serve.jsonl" 2>/dev/null || [ $i -ge 600 ]; do
  sleep 0.1; i=$((i + 1))
done
sleep "${PROBE_AFTER_S:-0.5}"
python "$PROBE" "$@" > "$OUT/probe_out.txt" 2>&1
wait $P
echo "sitl rc=$?" >> "$OUT/sitl_out.txt"
