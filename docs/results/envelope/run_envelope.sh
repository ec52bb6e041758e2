#!/bin/sh
# The envelope campaigns (issue 11), one after the other, resumable. From the repo root:
#   nohup nice -n 19 sh docs/results/envelope/run_envelope.sh > /tmp/camp_env.log 2>&1 &
# GRID=5x5x3x6 for the full grid (the default here is the 3x3x2x3, CPU was scarce).
set -u
PY=${PY:-python}
W=${WORKERS:-1}
G=${GRID:-3x3x2x3}
for S in aperture-low dive track-low track-keep-out; do
  $PY -m flightctl.cli campaign --workers "$W" --scenario $S --controllers mpc,st-mpc,zoro \
    --grid "$G" --out docs/results/envelope/$S-$G
done
$PY -m flightctl.cli campaign --workers "$W" --scenario aperture-low \
  --controllers mpc,st-mpc,zoro --grid inside:50 --out docs/results/envelope/aperture-low-inside50
