#!/bin/sh
# Wave 3 full-grid Tables V and VI with the current defaults (main 11709e1: infinite-tail,
# remark3 own-stage, envelope on, 51 deg tilt on the aperture), each controller with and
# without in-flight estimation. Frozen checkout /work/wt/camp6. Resumable.
# Stopped by the integrator after the two N = 25 settings (the sixth session's branches move
# every Table VI row and ST-MPC's Table V rows; run_full_baselines.sh took over the rest).
cd /work/wt/camp6
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp6 FLIGHTCTL_CACHE_DIR=/work/cache/camp6 OPENBLAS_NUM_THREADS=1
R=docs/results/wave3/full
K=mpc,st-mpc,st-mpc-lqr,zoro
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots --controllers $K "$@"; echo "$(date +%T) end rc=$?"; }
ap() { camp --scenario aperture --set horizon=$1 --set weights.velocity=$2 $3 --out $R/aperture-N$1-Qv$2$4; }
for s in "25 0.02" "25 0.05" "35 0.02" "35 0.05"; do ap $s "" ""; done
for T in track-A-yaw track-B-yaw track-A track-B; do camp --scenario $T --out $R/$T; done
for T in track-A track-A-yaw track-B track-B-yaw; do camp --scenario $T --estimate --out $R/$T-estimate; done
for s in "25 0.02" "25 0.05" "35 0.02" "35 0.05"; do ap $s --estimate -estimate; done
echo ALLDONE
