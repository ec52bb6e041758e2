#!/bin/sh
# Issue 14, the last batch as it was run on a loaded machine (load 10-12 on 2 cores): the
# cheaper variants of the zoRO coverage and of the OCP experiment first, then the track-B
# campaigns (resumable: re-run to complete them). From the repository root:
#   nohup nice -n 19 sh docs/results/run_tube_gains_4.sh > /tmp/tube_gains_4.log 2>&1 &
set -u
PY=${PY:-python}
W=${WORKERS:-1}
camp() { $PY -m flightctl.cli campaign --workers "$W" --no-plots "$@"; }
cov() { $PY -m flightctl.cli coverage --brief "$@"; }
[ -f docs/results/coverage/aperture-receding.json ] || cov --samples 50 --scenario aperture \
  --at 0.3 0.5 --set horizon=25 --set weights.velocity=0.05 --set tube_gains=receding \
  --json docs/results/coverage/aperture-receding.json
[ -f docs/results/coverage/track-B-zoro.json ] || cov --samples 30 --scenario track-B --at 3 \
  --controller zoro --json docs/results/coverage/track-B-zoro.json
[ -f docs/results/ocp_dare_terminal.jsonl ] || { $PY docs/results/ocp_dare_terminal.py \
  --samples 20 --scenarios track-B > docs/results/ocp_dare_terminal.jsonl.tmp && \
  mv docs/results/ocp_dare_terminal.jsonl.tmp docs/results/ocp_dare_terminal.jsonl; }
[ -f docs/results/coverage/track-B-yaw-receding.json ] || cov --samples 50 \
  --scenario track-B-yaw --at 3 6 --set tube_gains=receding \
  --json docs/results/coverage/track-B-yaw-receding.json
for TG in infinite-tail receding; do
  camp --scenario track-B --controllers st-mpc --set tube_gains=$TG \
    --out docs/results/track-B-$TG
done
