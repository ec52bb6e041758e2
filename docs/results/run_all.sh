#!/bin/sh
# The campaigns of docs/results, one after the other; each is resumable, so re-running this
# script after an interruption only flies the missing runs. From the repository root:
#   nohup sh docs/results/run_all.sh > /tmp/camp_all.log 2>&1 &
set -u
PY=${PY:-python}
W=${WORKERS:-2}
camp() { $PY -m flightctl.cli campaign --workers "$W" "$@"; }
camp --scenario track-A --controllers mpc,st-mpc,zoro --out docs/results/track-A
for N in 25 35; do
  for QV in 0.02 0.05; do
    camp --scenario aperture --controllers mpc,st-mpc,st-mpc-lqr,zoro \
      --set horizon=$N --set weights.velocity=$QV --out docs/results/aperture-N$N-Qv$QV
  done
done
$PY -m flightctl.cli campaign --combine docs/results/aperture-N25-Qv0.02 \
  docs/results/aperture-N25-Qv0.05 docs/results/aperture-N35-Qv0.02 \
  docs/results/aperture-N35-Qv0.05 --out docs/results/aperture
for N in 25 35; do
  for QV in 0.02 0.05; do
    camp --scenario aperture --controllers mpc,st-mpc,st-mpc-lqr,zoro --grid inside:200 \
      --set horizon=$N --set weights.velocity=$QV --out docs/results/aperture-inside-N$N-Qv$QV
  done
done
$PY -m flightctl.cli campaign --combine docs/results/aperture-inside-N25-Qv0.02 \
  docs/results/aperture-inside-N25-Qv0.05 docs/results/aperture-inside-N35-Qv0.02 \
  docs/results/aperture-inside-N35-Qv0.05 --out docs/results/aperture-inside
for S in track-A-yaw track-B track-B-yaw; do
  camp --scenario $S --controllers mpc,st-mpc,zoro --out docs/results/$S
done
$PY -m flightctl.cli campaign --combine docs/results/track-A docs/results/track-A-yaw \
  docs/results/track-B docs/results/track-B-yaw --out docs/results/tracking
