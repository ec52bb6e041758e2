#!/bin/sh
# Default flights, base (e4c643f) against this branch: `flightctl sim --json` r and u.
# usage: sh flights_moved.sh BASE_TREE BRANCH_TREE OUT_DIR (absolute paths); then
#        python ../full-s9/flights_moved.py OUT_DIR
BASE=$1; BRANCH=$2; OUT=$3; mkdir -p "$OUT"
for S in track-A track-B aperture; do
  for C in mpc st-mpc st-mpc-lqr zoro; do
    for E in "" "--estimate"; do
      for T in base branch; do
        TREE=$BASE; CACHE=/work/cache/s12-trackb-base
        [ $T = branch ] && TREE=$BRANCH && CACHE=/work/cache/s12-trackb
        # from inside the tree: `python -m` puts the working directory first on sys.path
        (cd "$TREE" && PYTHONPATH=$TREE FLIGHTCTL_CACHE_DIR=$CACHE \
          python -m flightctl.cli sim --scenario $S --controller $C $E -q \
          --json "$OUT/$S-$C${E:+-estimate}-$T.json" > /dev/null)
      done
    done
  done
done
