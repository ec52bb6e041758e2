#!/bin/sh
# Issue 14 section 4: zoRO's fixed gain K (F_{0|0} at hover) is a receding, full-horizon
# gain at every stage: its tubes' tail should hold like infinite-tail's, measured here.
# From the repository root:  nohup nice -n 19 sh docs/results/run_zoro_coverage.sh &
set -u
PY=${PY:-python}
cov() { $PY -m flightctl.cli coverage --samples 50 --brief --controller zoro "$@"; }
for S in track-A track-B; do
  [ -f docs/results/coverage/$S-zoro.json ] || cov --scenario $S --at 3 6 \
    --json docs/results/coverage/$S-zoro.json
done
[ -f docs/results/coverage/aperture-zoro.json ] || cov --scenario aperture --at 0.3 0.5 \
  --set horizon=25 --set weights.velocity=0.05 --json docs/results/coverage/aperture-zoro.json
