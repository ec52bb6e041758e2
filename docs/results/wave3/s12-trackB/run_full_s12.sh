#!/bin/sh
# The campaigns that settle issue 13's Table V target with the opt-in pair
# (first_sample_feedback: model, exact_sample_noise: model_error_std): every grid flown
# with estimation, with both settings. The defaults fly as main (flights_moved.txt), so
# main's grids stand; without --estimate the settings do nothing.
# Run from a frozen checkout CHECKOUT of the merged commit (as /work/wt/camp8 for full-s7).
# Resumable: run again and each campaign continues where it stopped.
CHECKOUT=${CHECKOUT:?set CHECKOUT to the frozen checkout}
cd "$CHECKOUT"
. /work/venv/bin/activate
export PYTHONPATH=$CHECKOUT FLIGHTCTL_CACHE_DIR=/work/cache/$(basename "$CHECKOUT") OPENBLAS_NUM_THREADS=1
R=docs/results/wave3/full-s12
K=mpc,st-mpc,st-mpc-lqr,zoro
S="--set estimation.first_sample_feedback=model --set estimation.exact_sample_noise=model_error_std"
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots $S "$@"; echo "$(date +%T) end rc=$?"; }
ap() { camp --controllers $1 --scenario aperture --set horizon=$2 --set weights.velocity=$3 --estimate --out $R/aperture-N$2-Qv$3-estimate-first-sample$4; }
# Table V with estimation (issue 13 Sect. 3): the eight variants need these four controllers
for T in track-B track-A track-A-yaw track-B-yaw; do
  camp --controllers $K --scenario $T --estimate --out $R/$T-estimate-first-sample
done
# Table VI with estimation: N = 25 all four (P_nie,nbs), N = 35 ST-MPC (as full-s7)
ap $K 25 0.02
ap $K 25 0.05
ap st-mpc 35 0.02 -st-mpc
ap st-mpc 35 0.05 -st-mpc
echo ALLDONE
