#!/bin/sh
# Issue 11 Sect. 5: the envelope scenarios' full grids (MPC, ST-MPC, zoRO), flown from the
# frozen main 3f21d87 (same default flights as c56674a). Waits for the track-B-yaw queue
# (/work/logs/full_s9.log) first. Resumable: run again to fly what is missing.
while ! grep -q ALLDONE /work/logs/full_s9.log; do sleep 30; done
cd /work/wt/camp10
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp10 FLIGHTCTL_CACHE_DIR=/work/cache/camp10 OPENBLAS_NUM_THREADS=1
E=docs/results/envelope/full-s10
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots "$@"; echo "$(date +%T) end rc=$?"; }
camp --controllers mpc,st-mpc,zoro --scenario aperture-low --out $E/aperture-low
camp --controllers mpc,st-mpc,zoro --scenario aperture-low --grid inside:50 --out $E/aperture-low-inside50
camp --controllers mpc,st-mpc,zoro --scenario dive --out $E/dive
camp --controllers mpc,st-mpc,zoro --scenario track-low --out $E/track-low
camp --controllers mpc,st-mpc,zoro --scenario track-keep-out --out $E/track-keep-out
echo ALLDONE
