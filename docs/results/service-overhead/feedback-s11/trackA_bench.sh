#!/bin/bash
# `flightctl bench --scenario track-A --controllers st-mpc --horizon 25`, base tree then this
# branch with qp.affine_feedback (the scenario file from affine_config.sh), uptime beside:
#   BASE=/tmp/s11-feedback-base bash trackA_bench.sh OUT_DIR
set -e
out=$(mkdir -p "${1:?usage: trackA_bench.sh OUT_DIR}" && cd "$1" && pwd)
here=$(cd "$(dirname "$0")/../../../.." && pwd)
sc=$(bash "$here/docs/results/service-overhead/feedback-s11/affine_config.sh" "$out/config" 0)
for v in base affine; do
  f="$out/trackA_$v.txt"; uptime > "$f"
  if [ $v = base ]; then
    (cd "$BASE" && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=${BASE_CACHE:-/work/cache/s11-feedback-base} \
        python -m flightctl.cli bench --scenario track-A --controllers st-mpc --horizon 25) >> "$f" 2>&1
  else
    (cd "$here" && python -m flightctl.cli bench --scenario "$sc" --controllers st-mpc --horizon 25) >> "$f" 2>&1
  fi
  uptime >> "$f"
done
