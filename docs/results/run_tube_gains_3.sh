#!/bin/sh
# Issue 14 measurements in the order they were finally run (the coverage sweep, zoRO and
# ST-MPC-LQR coverage, the two experiment scripts, then the campaigns); each step skips what
# is already stored, campaigns resume. From the repository root:
#   nohup nice -n 19 sh docs/results/run_tube_gains_3.sh > /tmp/tube_gains_3.log 2>&1 &
set -u
PY=${PY:-python}
W=${WORKERS:-1}
camp() { $PY -m flightctl.cli campaign --workers "$W" --no-plots "$@"; }
cov() { $PY -m flightctl.cli coverage --samples 50 --brief "$@"; }
once() {  # once OUT COMMAND...: run COMMAND into OUT unless OUT exists
  out=$1; shift
  [ -f "$out" ] || { "$@" > "$out.tmp" && mv "$out.tmp" "$out"; }
}
for TG in paper infinite-tail receding; do
  for S in track-A track-A-yaw track-B track-B-yaw; do
    [ -f docs/results/coverage/$S-$TG.json ] || cov --scenario $S --at 3 6 \
      --set tube_gains=$TG --json docs/results/coverage/$S-$TG.json
  done
  [ -f docs/results/coverage/aperture-$TG.json ] || cov --scenario aperture --at 0.3 0.5 \
    --set horizon=25 --set weights.velocity=0.05 --set tube_gains=$TG \
    --json docs/results/coverage/aperture-$TG.json
done
for S in track-A track-B; do
  [ -f docs/results/coverage/$S-zoro.json ] || cov --scenario $S --at 3 6 --controller zoro \
    --json docs/results/coverage/$S-zoro.json
done
[ -f docs/results/coverage/aperture-zoro.json ] || cov --scenario aperture --at 0.3 0.5 \
  --controller zoro --set horizon=25 --set weights.velocity=0.05 \
  --json docs/results/coverage/aperture-zoro.json
once docs/results/ocp_dare_terminal.jsonl $PY docs/results/ocp_dare_terminal.py --samples 30
once docs/results/receding_variants.jsonl $PY docs/results/receding_variants.py --samples 30
for TG in infinite-tail receding; do
  camp --scenario track-B --controllers st-mpc --set tube_gains=$TG \
    --out docs/results/track-B-$TG
done
for TG in paper infinite-tail receding; do
  [ -f docs/results/coverage/aperture-lqr-$TG.json ] || cov --scenario aperture --at 0.3 0.5 \
    --controller st-mpc-lqr --set horizon=25 --set weights.velocity=0.05 \
    --set tube_gains=$TG --json docs/results/coverage/aperture-lqr-$TG.json
done
for S in track-A-yaw track-B-yaw; do
  [ -f docs/results/coverage/$S-zoro.json ] || cov --scenario $S --at 3 6 --controller zoro \
    --json docs/results/coverage/$S-zoro.json
done
for TG in infinite-tail receding; do
  for N in 25 35; do
    for QV in 0.02 0.05; do
      camp --scenario aperture --controllers st-mpc --set horizon=$N --set weights.velocity=$QV \
        --set tube_gains=$TG --out docs/results/aperture-N$N-Qv$QV-$TG
    done
  done
done
