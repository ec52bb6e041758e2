#!/bin/bash
# A track-A scenario file flying qp.affine_feedback (with STEPS active-set steps, default 0),
# for `flightctl bench --scenario FILE` (which has no --set):
#   bash docs/results/service-overhead/feedback-s11/affine_config.sh OUT_DIR [STEPS]
#   -> OUT_DIR/track-A-affine-STEPS.yaml (and its controller YAML; absolute paths)
set -e
out=$(mkdir -p "${1:?usage: affine_config.sh OUT_DIR [STEPS]}" && cd "$1" && pwd)
steps=${2:-0}
here=$(cd "$(dirname "$0")/../../../.." && pwd)
{ cat "$here/config/controllers/tracking_sim.yaml"
  printf 'qp:\n  affine_feedback: true\n  affine_feedback_steps: %s\n' "$steps"; } \
    > "$out/tracking_sim_affine_$steps.yaml"
sed "s|^controller: tracking_sim|controller: $out/tracking_sim_affine_$steps.yaml|" \
    "$here/config/scenarios/track-A.yaml" > "$out/track-A-affine-$steps.yaml"
echo "$out/track-A-affine-$steps.yaml"
