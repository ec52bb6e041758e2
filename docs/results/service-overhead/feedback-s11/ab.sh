#!/bin/bash
# Interleaved A/B of `flightctl bench --service-overhead S` (base tree, this branch with
# qp.affine_feedback, and with affine_feedback_steps=3) in rounds of two benches (about 4.3
# minutes on the loaded VM), the campaign paused for each round only, `uptime` beside every
# figure; ROUNDS (default "base,affine affine3,base affine,affine3": each variant twice):
#   BASE=/tmp/s11-feedback-base S=60 bash ab.sh OUT_DIR
set -e
out=$(mkdir -p "${1:?usage: ab.sh OUT_DIR}" && cd "$1" && pwd)
here=$(cd "$(dirname "$0")/../../../.." && pwd)
s=${S:-60}
trap 'kill -CONT -- $(cat /work/campaign_pids) 2>/dev/null' EXIT
declare -A seen
for round in ${ROUNDS:-base,affine affine3,base affine,affine3}; do
  kill -STOP -- $(cat /work/campaign_pids) 2>/dev/null || true
  for v in ${round//,/ }; do
    seen[$v]=$(( ${seen[$v]:-0} + 1 )); rep=${seen[$v]}
    f="$out/${v}_$rep.txt"
    uptime > "$f"
    case $v in
      base) (cd "$BASE" && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=${BASE_CACHE:-/work/cache/s11-feedback-base} \
               python -m flightctl.cli bench --service-overhead "$s") >> "$f" 2>&1 ;;
      affine) (cd "$here" && AFFINE_COUNTS="$out/${v}_$rep.counts" python \
               docs/results/service-overhead/feedback-s11/bench_with.py "$s" qp.affine_feedback=true) >> "$f" 2>&1 ;;
      affine3) (cd "$here" && AFFINE_COUNTS="$out/${v}_$rep.counts" python \
               docs/results/service-overhead/feedback-s11/bench_with.py "$s" qp.affine_feedback=true \
               qp.affine_feedback_steps=3) >> "$f" 2>&1 ;;
    esac
    uptime >> "$f"
  done
  kill -CONT -- $(cat /work/campaign_pids) 2>/dev/null || true
  sleep 20
done
for f in "$out"/*_[0-9].txt; do
  echo "== $(basename "$f") $(head -1 "$f" | sed 's/.*load/load/')"
  grep -E "receive-to-send|of which feedback|controller ms|cycle work|service overhead|timer probe|skipped" "$f"
  [ -f "${f%.txt}.counts" ] && cat "${f%.txt}.counts"
done > "$out/summary.txt"
