#!/bin/sh
# s12-trackb's pair on the full grids (thirteenth session, frozen checkout of 9e7168b at CHECKOUT):
# ST-MPC on the four tracks with estimation, then the other controllers (resumable; the
# session flew ST-MPC's four grids, the rest was still queued when it ended)
CHECKOUT=${CHECKOUT:-/work/wt/camp13}
cd "$CHECKOUT"
. /work/venv/bin/activate
export PYTHONPATH=$CHECKOUT FLIGHTCTL_CACHE_DIR=/work/cache/$(basename $CHECKOUT) OPENBLAS_NUM_THREADS=1
R=docs/results/wave3/full-s13
S="--set estimation.first_sample_feedback=model --set estimation.exact_sample_noise=model_error_std"
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots --progress-interval 300 $S "$@"; echo "$(date +%T) end rc=$?"; }
for K in st-mpc; do for T in track-B track-B-yaw track-A track-A-yaw; do
  camp --controllers $K --scenario $T --estimate --out $R/$T-estimate-pair-$K
done; done
for K in st-mpc-lqr; do for T in track-B track-B-yaw; do
  camp --controllers $K --scenario $T --estimate --out $R/$T-estimate-pair-$K
done; done
for K in zoro mpc; do for T in track-B track-B-yaw; do
  camp --controllers $K --scenario $T --estimate --out $R/$T-estimate-pair-$K
done; done
echo ALLDONE
