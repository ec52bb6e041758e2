#!/bin/sh
# Issue 14 section 3: coverage of the input tubes with remark3=own-stage (tube_gains
# infinite-tail) where it was missing: track-A, track-A-yaw at 3 and 6 s, the aperture
# (N = 25, Q_v = 0.05, as the other aperture coverage files) at 0.3 and 0.5 s. track-B and
# track-B-yaw are in remark3-own-stage-track-B*.json. One at a time; skips what exists.
# From the repository root:  nohup nice -n 19 sh docs/results/run_own_stage_coverage.sh &
set -u
PY=${PY:-python}
OUT=docs/results/coverage
cov() {  # cov NAME ARGS...: text summary in NAME.txt, results with provenance in NAME.json
  N=$1; shift
  [ -f $OUT/$N.json ] && return
  echo "$(uptime)" > $OUT/$N.txt
  $PY -m flightctl.cli coverage --samples 50 --set tube_gains=infinite-tail \
    --set remark3=own-stage "$@" --json $OUT/$N.json.tmp >> $OUT/$N.txt && \
    mv $OUT/$N.json.tmp $OUT/$N.json
  echo "$(uptime)" >> $OUT/$N.txt
}
cov remark3-own-stage-track-A --scenario track-A --at 3 6
cov remark3-own-stage-track-A-yaw --scenario track-A-yaw --at 3 6
cov remark3-own-stage-aperture --scenario aperture --at 0.3 0.5 --set horizon=25 \
  --set weights.velocity=0.05
