#!/bin/sh
# Issue 14, second batch (after run_tube_gains.sh): zoRO and ST-MPC-LQR coverage, the DARE
# terminal cost in the OCP, then more campaigns. From the repository root:
#   nohup nice -n 19 sh docs/results/run_tube_gains_2.sh > /tmp/tube_gains_2.log 2>&1 &
set -u
PY=${PY:-python}
W=${WORKERS:-1}
camp() { $PY -m flightctl.cli campaign --workers "$W" --no-plots "$@"; }
cov() { $PY -m flightctl.cli coverage --samples 50 --brief "$@"; }
for S in track-A track-A-yaw track-B track-B-yaw; do
  [ -f docs/results/coverage/$S-zoro.json ] || cov --scenario $S --at 3 6 --controller zoro \
    --json docs/results/coverage/$S-zoro.json
done
[ -f docs/results/coverage/aperture-zoro.json ] || cov --scenario aperture --at 0.3 0.5 \
  --controller zoro --set horizon=25 --set weights.velocity=0.05 \
  --json docs/results/coverage/aperture-zoro.json
for TG in paper infinite-tail receding; do
  [ -f docs/results/coverage/aperture-lqr-$TG.json ] || cov --scenario aperture --at 0.3 0.5 \
    --controller st-mpc-lqr --set horizon=25 --set weights.velocity=0.05 \
    --set tube_gains=$TG --json docs/results/coverage/aperture-lqr-$TG.json
done
[ -f docs/results/ocp_dare_terminal.jsonl ] || \
  $PY docs/results/ocp_dare_terminal.py > docs/results/ocp_dare_terminal.jsonl.tmp && \
  mv docs/results/ocp_dare_terminal.jsonl.tmp docs/results/ocp_dare_terminal.jsonl
[ -f docs/results/receding_variants.jsonl ] || \
  $PY docs/results/receding_variants.py > docs/results/receding_variants.jsonl.tmp && \
  mv docs/results/receding_variants.jsonl.tmp docs/results/receding_variants.jsonl
for TG in infinite-tail receding; do
  for N in 25 35; do
    for QV in 0.02 0.05; do
      camp --scenario aperture --controllers st-mpc --set horizon=$N --set weights.velocity=$QV \
        --set tube_gains=$TG --out docs/results/aperture-N$N-Qv$QV-$TG
    done
  done
done
