#!/bin/bash
# Default flights, base e4c643f against this branch: `flightctl sim --json` of the
# noise-free --estimate flights (track-A, track-B, aperture, ST-MPC, the example dp), then
# compare_sims.py on r and u. Niced.
set -u
OUT=$1
BR=/work/wt/s12-start; BASE=/tmp/s12-start-base
. /work/venv/bin/activate
for sc in track-A track-B aperture; do
  for tree in base branch; do
    if [ $tree = base ]; then T=$BASE; C=/work/cache/s12-start-base; else T=$BR; C=/work/cache/s12-start; fi
    (cd $T && PYTHONPATH=$T FLIGHTCTL_CACHE_DIR=$C nice -n 5 python -m flightctl.cli sim \
       --scenario $sc --controller st-mpc --dp 0.03 -0.02 0.01 0.1 --estimate -q \
       --json $OUT/sim_${sc}_${tree}.json > /dev/null 2>&1)
  done
done
echo done
