#!/bin/sh
# Wave 3 full-grid Table V, the rows no branch of the sixth session moves: MPC, ST-MPC-LQR and
# zoRO on the four tracks, with and without in-flight estimation, from the frozen checkout
# /work/wt/camp6 (main 11709e1). ST-MPC's rows and Table VI are flown from the merged main.
cd /work/wt/camp6
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp6 FLIGHTCTL_CACHE_DIR=/work/cache/camp6 OPENBLAS_NUM_THREADS=1
R=docs/results/wave3/full
K=mpc,st-mpc-lqr,zoro
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots --controllers $K "$@"; echo "$(date +%T) end rc=$?"; }
for T in track-A track-A-yaw track-B track-B-yaw; do camp --scenario $T --out $R/$T; camp --scenario $T --estimate --out $R/$T-estimate; done
echo ALLDONE
