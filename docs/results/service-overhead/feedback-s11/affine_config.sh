#!/bin/bash
# Writes a service configuration that flies config/flightctl.yaml with qp.affine_feedback on:
#   bash docs/results/service-overhead/feedback-s11/affine_config.sh OUT_DIR  -> OUT_DIR/service.yaml
# (a controller YAML = tracking_sim.yaml + the key, a scenario YAML = track-A.yaml pointing
# at it, the service YAML = flightctl.yaml pointing at that; absolute paths)
set -e
out=$(mkdir -p "${1:?usage: affine_config.sh OUT_DIR}" && cd "$1" && pwd)
here=$(cd "$(dirname "$0")/../../../.." && pwd)
{ cat "$here/config/controllers/tracking_sim.yaml"; printf 'qp:\n  affine_feedback: true\n'; } \
    > "$out/tracking_sim_affine.yaml"
sed "s|^controller: tracking_sim|controller: $out/tracking_sim_affine.yaml|; s|^vehicle: iris_sim|vehicle: $here/config/vehicles/iris_sim.yaml|" \
    "$here/config/scenarios/track-A.yaml" > "$out/track-A-affine.yaml"
sed "s|^scenario: track-A |scenario: $out/track-A-affine.yaml |" "$here/config/flightctl.yaml" \
    > "$out/service.yaml"
grep -q "affine" "$out/service.yaml"
echo "$out/service.yaml"
