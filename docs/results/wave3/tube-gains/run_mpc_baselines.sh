#!/bin/sh
# Standard MPC on the same coarse grid for the four aperture tables, the baseline of
# P_nie,nbs and t_p: run_wave3.sh flies its `baselines` (mpc, zoro) last, after every
# ST-MPC-LQR variant, so they were not expected to land this session. Same flights as
# main 81f337b (this tree's flightctl/ and config/ are that commit's). Resumable.
# From the repository root:  nohup nice -n 19 sh docs/results/wave3/tube-gains/run_mpc_baselines.sh &
set -u
R=docs/results/wave3/tube-gains
for N in 25 35; do
  for Q in 0.02 0.05; do
    python -m flightctl.cli campaign --workers 1 --no-plots --grid 3x3x3x3 --scenario aperture \
      --controllers mpc --set horizon=$N --set weights.velocity=$Q --out $R/aperture-N$N-Qv$Q/mpc
  done
done
