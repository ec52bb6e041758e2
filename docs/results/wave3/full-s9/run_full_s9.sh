#!/bin/sh
# The full-grid campaigns of this folder, from a frozen `git archive` of b8a8880 in the
# working directory (resumable; niced, 2 workers). The first three were started by hand with
# these commands (the Q_v 0.02 one with 1 worker, beside the track-B one).
R=${1:-/work/wt/s9-adaptive/docs/results/wave3/full-s9}
PR="--estimate --set estimation.tube_quantile=per-row"
camp() { echo "$(date +%T) start $* $(uptime | sed 's/.*load/load/')"; nice -n 5 python -m flightctl.cli campaign --workers 2 --no-plots "$@"; echo "$(date +%T) end rc=$?"; }
if [ "$2" != second ]; then
  camp --controllers st-mpc --scenario track-B $PR --out $R/track-B-estimate-st-mpc-per-row
  for Q in 0.02 0.05; do
    camp --controllers st-mpc --scenario aperture --set horizon=25 --set weights.velocity=$Q $PR \
      --out $R/aperture-N25-Qv$Q-estimate-st-mpc-per-row
  done
fi
# second pass: zoRO with the same change on track-B (W is shared), ST-MPC on track-A
camp --controllers zoro --scenario track-B $PR --out $R/track-B-estimate-zoro-per-row
camp --controllers st-mpc --scenario track-A $PR --out $R/track-A-estimate-st-mpc-per-row
echo ALLDONE
