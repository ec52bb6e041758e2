#!/bin/sh
# Two processes + the probe: track-A, the probe starts 4 s after the SITL (about 3 s into
# the flight, after the service's start-up), 1 s at 100 Hz. Outputs beside this script.
D=$(dirname "$0")
flightctl sitl --scenario track-A --with-serve --log $D/plant.jsonl --serve-log $D/serve.jsonl \
  --json $D/outcome.json > $D/sitl_out.txt 2>&1 &
P=$!
sleep 4
python $D/../probe_reset_flood.py 14540 1.0 100 > $D/probe_out.txt 2>&1
wait $P
echo "sitl rc=$?" >> $D/sitl_out.txt
