#!/bin/sh
# Issue 14 measurements, one at a time, resumable campaigns (re-running flies only what is
# missing). From the repository root:
#   nohup nice -n 19 sh docs/results/run_tube_gains.sh > /tmp/tube_gains.log 2>&1 &
set -u
PY=${PY:-python}
W=${WORKERS:-1}
camp() { $PY -m flightctl.cli campaign --workers "$W" --no-plots "$@"; }
cov() { $PY -m flightctl.cli coverage --samples 50 --brief "$@"; }
for TG in infinite-tail receding; do
  camp --scenario aperture --controllers st-mpc --set horizon=25 --set weights.velocity=0.05 \
    --set tube_gains=$TG --out docs/results/aperture-N25-Qv0.05-$TG
done
for TG in paper infinite-tail receding; do
  for S in track-A track-A-yaw track-B track-B-yaw; do
    [ -f docs/results/coverage/$S-$TG.json ] || cov --scenario $S --at 3 6 \
      --set tube_gains=$TG --json docs/results/coverage/$S-$TG.json
  done
  [ -f docs/results/coverage/aperture-$TG.json ] || cov --scenario aperture --at 0.3 0.5 \
    --set horizon=25 --set weights.velocity=0.05 --set tube_gains=$TG \
    --json docs/results/coverage/aperture-$TG.json
done
for TG in infinite-tail receding; do
  camp --scenario track-B --controllers st-mpc --set tube_gains=$TG \
    --out docs/results/track-B-$TG
done
