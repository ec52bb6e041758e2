#!/bin/sh
# A/B of issue 13's track-B gap: base (main d8cd9ca, `git archive` into $BASE) against this
# branch with `estimation.tube_quantile: per-row`, one process, results appended as JSON lines.
# usage: sh run_ab.sh BASE_TREE BRANCH_TREE OUT_DIR
BASE=$1; BRANCH=$2; OUT=$3; D=$(dirname "$0")
ab() {  # tree label scenario kind points settings
  echo "$(date +%T) $2 $3 $4 $(uptime | sed 's/.*load/load/')" >> "$OUT/ab.log"
  PYTHONPATH=$1 FLIGHTCTL_CACHE_DIR=/work/cache/s9-adaptive-$2 python "$D/ab_subset.py" "$3" "$4" "$5" "$6" \
    | sed "s/^{/{\"tree\": \"$2\", \"scenario\": \"$3\", /" >> "$OUT/ab.jsonl"
}
E='"estimation.enabled": true'
PR='"estimation.tube_quantile": "per-row"'
AP='"horizon": 25, "weights.velocity": 0.05'
ab "$BASE" base track-B st-mpc "$D/trackB_subset_points.json" "{$E}"
ab "$BRANCH" branch track-B st-mpc "$D/trackB_subset_points.json" "{$E, $PR}"
ab "$BASE" base track-B zoro "$D/trackB_subset_points.json" "{$E}"
ab "$BRANCH" branch track-B zoro "$D/trackB_subset_points.json" "{$E, $PR}"
ab "$BASE" base aperture st-mpc "$D/aperture_grid30_points.json" "{$E, $AP}"
ab "$BRANCH" branch aperture st-mpc "$D/aperture_grid30_points.json" "{$E, $PR, $AP}"
ab "$BASE" base track-A st-mpc "$D/trackA_grid30_points.json" "{$E}"
ab "$BRANCH" branch track-A st-mpc "$D/trackA_grid30_points.json" "{$E, $PR}"
echo "$(date +%T) done" >> "$OUT/ab.log"
