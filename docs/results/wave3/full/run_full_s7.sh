#!/bin/sh
# Wave 3 full grid, seventh session: what the sixth session did not fly with its defaults, all
# four controllers per folder, from the frozen checkout /work/wt/camp8 (main 0cc8074: the
# sixth session's defaults; its later commits fly the same sim flights). Resumable: run it
# again and each campaign continues where it stopped. Order = what the open issues need
# first: Table VI with estimation (issue 13), Table V's other tracks (issues 11, 13), the
# envelope scenarios of issue 11 (MPC, ST-MPC, zoRO as the issue names them), N = 35.
cd /work/wt/camp8
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp8 FLIGHTCTL_CACHE_DIR=/work/cache/camp8 OPENBLAS_NUM_THREADS=1
R=docs/results/wave3/full-s7
E=docs/results/envelope/full-s7
K=mpc,st-mpc,st-mpc-lqr,zoro
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots "$@"; echo "$(date +%T) end rc=$?"; }
ap() { camp --controllers $K --scenario aperture --set horizon=$1 --set weights.velocity=$2 --out $R/aperture-N$1-Qv$2$3 $4; }
ap 25 0.02 -estimate --estimate
ap 25 0.05 -estimate --estimate
for T in track-A-yaw track-B track-B-yaw; do
  camp --controllers $K --scenario $T --out $R/$T
  camp --controllers $K --scenario $T --estimate --out $R/$T-estimate
done
for S in aperture-low dive track-low track-keep-out; do
  camp --controllers mpc,st-mpc,zoro --scenario $S --out $E/$S
done
ap 35 0.02
ap 35 0.05
ap 35 0.02 -estimate --estimate
ap 35 0.05 -estimate --estimate
echo ALLDONE
