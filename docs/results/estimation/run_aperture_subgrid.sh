#!/bin/sh
# Table VI (aperture, N = 25, Q_v = 0.05) on a 3x3x1x3 sub-grid of P, ST-MPC with and without
# the estimator, niced, one worker (the machine was shared by six sessions).
set -e
cd "$(dirname "$0")/../../.."
C="nice -n 19 flightctl campaign --workers 1 --scenario aperture --controllers st-mpc,mpc --grid 3x3x1x3 --set horizon=25 --set weights.velocity=0.05 --no-plots"
$C --estimate --out docs/results/estimation/aperture-N25-Qv0.05-3x3x1x3-estimate
$C --out docs/results/estimation/aperture-N25-Qv0.05-3x3x1x3
