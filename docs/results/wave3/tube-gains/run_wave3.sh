#!/bin/sh
# Issue 14: Tables V and VI per tube_gains on the coarse 3x3x3x3 grid (81 points, 9 inside E_p),
# from the frozen checkout /work/wt/camp3 (main 81f337b). Resumable. Kept as it was run;
# to re-run elsewhere, change the cd below to a checkout of 81f337b (new config fields change
# a campaign's identity) and the venv path to yours.
cd /work/wt/camp3
. /work/venv/bin/activate
export PYTHONPATH=/work/wt/camp3 FLIGHTCTL_CACHE_DIR=/work/cache/camp3
R=docs/results/wave3/tube-gains
G=3x3x3x3
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots --grid $G "$@"; echo "$(date +%T) end rc=$?"; }
TABLES="track-A track-B aperture:25:0.02 aperture:25:0.05 track-A-yaw track-B-yaw aperture:35:0.02 aperture:35:0.05"
table() {  # $1 table spec, $2 controllers, $3 variant name, rest: sets
  T=$1; K=$2; V=$3; shift 3
  case $T in
    aperture:*) N=$(echo $T | cut -d: -f2); Q=$(echo $T | cut -d: -f3)
      camp --scenario aperture --controllers $K --set horizon=$N --set weights.velocity=$Q "$@" --out $R/aperture-N$N-Qv$Q/$V ;;
    *) camp --scenario $T --controllers $K "$@" --out $R/$T/$V ;;
  esac
}
for T in $TABLES; do
  table $T st-mpc paper --set tube_gains=paper
  table $T st-mpc infinite-tail --set tube_gains=infinite-tail
  table $T st-mpc receding --set tube_gains=receding
  table $T st-mpc own-stage --set tube_gains=infinite-tail --set remark3=own-stage
done
for T in $TABLES; do
  table $T st-mpc-lqr lqr-paper --set tube_gains=paper
  table $T st-mpc-lqr lqr-infinite-tail --set tube_gains=infinite-tail
  table $T st-mpc-lqr lqr-receding --set tube_gains=receding
done
for T in $TABLES; do table $T mpc,zoro baselines; done
echo ALLDONE
