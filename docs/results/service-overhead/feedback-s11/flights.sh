#!/bin/bash
# `flightctl sim --json` of ST-MPC on five scenarios, base tree against this branch with
# controller settings (default: qp.affine_feedback=true), r and u compared:
#   BASE=/tmp/s11-feedback-base bash flights.sh OUT_DIR [KEY=VALUE ...]
set -e
out=${1:?usage: flights.sh OUT_DIR [KEY=VALUE ...]}; shift
sets=("$@"); [ ${#sets[@]} -eq 0 ] && sets=(qp.affine_feedback=true)
args=(); for s in "${sets[@]}"; do args+=(--set "$s"); done
tag=$(IFS=_; echo "${sets[*]}" | tr '=.' '-_')
branch=$(cd "$(dirname "$0")/../../../.." && pwd)
out=$(mkdir -p "$out" && cd "$out" && pwd)
for sc in track-A track-B aperture aperture-low dive; do
  [ -f "$out/base_$sc.json" ] || (cd "$BASE" && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=${BASE_CACHE:-/work/cache/s11-feedback-base} \
      python -m flightctl.cli sim --scenario $sc --controller st-mpc --json "$out/base_$sc.json" > /dev/null)
  (cd "$branch" && python -m flightctl.cli sim --scenario $sc --controller st-mpc "${args[@]}" \
      --json "$out/${tag}_$sc.json" > /dev/null)
  python - "$out/base_$sc.json" "$out/${tag}_$sc.json" "$sc" <<'PY' | tee -a "$out/${tag}.txt"
import json, sys, numpy as np
a, b = (json.load(open(f)) for f in sys.argv[1:3])
def get(d, k):
    return np.asarray(d[k] if k in d else d["record"][k], float)
r = np.abs(get(a, "r") - get(b, "r")).max(); u = np.abs(get(a, "u") - get(b, "u")).max()
print(f"{sys.argv[3]:13s} max |r - r_base| {r:.3e} m  max |u - u_base| {u:.3e}  "
      f"success {a.get('success')} / {b.get('success')}")
PY
done
