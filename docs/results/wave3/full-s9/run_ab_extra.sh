#!/bin/sh
# The second A/B pass (see README): track-A's three worst adaptive ST-MPC grid points and the
# three aperture N = 25, Q_v = 0.02 points adaptive ST-MPC fails in full-s7.
# usage: sh run_ab_extra.sh BASE_TREE BRANCH_TREE OUT_DIR
BASE=$1; BRANCH=$2; OUT=$3; D=$(dirname "$0")
ab() {  # tree label case scenario kind points settings
  echo "$(date +%T) $2 $3 $5 $(uptime | sed 's/.*load/load/')" >> "$OUT/ab.log"
  PYTHONPATH=$1 FLIGHTCTL_CACHE_DIR=/work/cache/s9-adaptive-$2 python "$D/ab_subset.py" "$4" "$5" "$6" "$7" \
    | sed "s/^{/{\"tree\": \"$2\", \"scenario\": \"$3\", /" >> "$OUT/ab.jsonl"
}
E='"estimation.enabled": true'
PR='"estimation.tube_quantile": "per-row"'
AQ='"horizon": 25, "weights.velocity": 0.02'
ab "$BASE" base track-A-worst track-A st-mpc "$D/trackA_worst_points.json" "{$E}"
ab "$BRANCH" branch track-A-worst track-A st-mpc "$D/trackA_worst_points.json" "{$E, $PR}"
ab "$BASE" base aperture-Qv0.02-failed aperture st-mpc "$D/aperture_q002_failed_points.json" "{$E, $AQ}"
ab "$BRANCH" branch aperture-Qv0.02-failed aperture st-mpc "$D/aperture_q002_failed_points.json" "{$E, $PR, $AQ}"
echo "$(date +%T) done (extra)" >> "$OUT/ab.log"
