#!/bin/sh
# NEES on grid points: full-s9's five track-B screening points and track-A's three worst
# (exact estimates and odometry noise), appended to OUT
OUT=${1:-nees_grid.jsonl}
H=$(dirname "$0")
NOISE='[0.002, 0.01, 0.001, 0.01]'
nice -n 5 python "$H/nees_closed_loop.py" "$OUT" track-B st-mpc "$H/screening_points.json" '{}'
nice -n 5 python "$H/nees_closed_loop.py" "$OUT" track-B st-mpc "$H/screening_points.json" '{}' "$NOISE"
nice -n 5 python "$H/nees_closed_loop.py" "$OUT" track-A st-mpc "$H/../full-s9/trackA_worst_points.json" '{}'
nice -n 5 python "$H/nees_closed_loop.py" "$OUT" track-A st-mpc "$H/../full-s9/trackA_worst_points.json" '{}' "$NOISE"
