#!/bin/sh
# Re-fly of Tables V and VI with the wave-2 defaults (envelope on, tube_gains infinite-tail),
# and Table V track-A with in-flight estimation. Resumable: re-running flies only missing runs.
#   nohup nice -n 19 sh docs/results/wave2/run_wave2.sh > /tmp/wave2.log 2>&1 &
set -u
PY=${PY:-python}
W=${WORKERS:-2}
R=docs/results/wave2
camp() { $PY -m flightctl.cli campaign --workers "$W" "$@"; }
aperture() {
  camp --scenario aperture --controllers mpc,st-mpc,st-mpc-lqr,zoro \
    --set horizon=$1 --set weights.velocity=$2 --out $R/aperture-N$1-Qv$2
}
aperture 25 0.02
aperture 25 0.05
camp --scenario track-A --controllers mpc,st-mpc,zoro --out $R/track-A
camp --scenario track-A --controllers mpc,st-mpc,zoro --set estimation.enabled=true \
  --out $R/track-A-estimate
aperture 35 0.02
aperture 35 0.05
$PY -m flightctl.cli campaign --combine $R/aperture-N25-Qv0.02 $R/aperture-N25-Qv0.05 \
  $R/aperture-N35-Qv0.02 $R/aperture-N35-Qv0.05 --out $R/aperture
for S in track-B track-B-yaw track-A-yaw; do
  camp --scenario $S --controllers mpc,st-mpc,zoro --out $R/$S
done
$PY -m flightctl.cli campaign --combine $R/track-A $R/track-B $R/track-A-yaw $R/track-B-yaw \
  --out $R/tracking
