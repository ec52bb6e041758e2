#!/bin/sh
# The per-cycle infeasibility measurement over the coarse grids, for one version of the code.
#   CODE=/path/to/tree (flightctl/, sitl/, config/) TAG=name OUT=dir sh run_grid.sh
# Appends to $OUT/$TAG.jsonl (resumable), states in $OUT/states-$TAG/ (not committed).
HERE=$(cd "$(dirname "$0")" && pwd)
export PYTHONPATH=$CODE
M="python $HERE/infeasible_cycles.py --tag $TAG --out $OUT/$TAG.jsonl --save-states $OUT/states-$TAG"
K=mpc,st-mpc,st-mpc-lqr,zoro
$M --scenario aperture --controllers $K --grid 3x3x3x3 --set horizon=25
# N = 35: its own tag
python $HERE/infeasible_cycles.py --tag $TAG-N35 --out $OUT/$TAG.jsonl --save-states $OUT/states-$TAG \
  --scenario aperture --controllers $K --grid 3x3x3x3 --set horizon=35
for S in aperture-low aperture-dive; do $M --scenario $S --controllers $K --grid 3x3x3x3; done
for S in dive track-keep-out track-low track-A track-B; do $M --scenario $S --controllers $K --grid 3x3x1x3; done
echo ALLDONE
