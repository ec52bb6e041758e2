#!/bin/sh
# Default flights, base (main d8cd9ca) against this branch: `flightctl sim --json` r and u.
# usage: sh flights_moved.sh BASE_TREE BRANCH_TREE OUT_DIR (absolute paths)   (then python flights_moved.py OUT_DIR)
BASE=$1; BRANCH=$2; OUT=$3; mkdir -p "$OUT"
for S in track-A track-B aperture; do
  for C in st-mpc zoro; do
    for E in "" "--estimate"; do
      for T in base branch; do
        TREE=$BASE; [ $T = branch ] && TREE=$BRANCH
        # from inside the tree: `python -m` puts the working directory first on sys.path
        (cd "$TREE" && PYTHONPATH=$TREE FLIGHTCTL_CACHE_DIR=/work/cache/s9-adaptive-$T \
          python -m flightctl.cli sim --scenario $S --controller $C $E -q \
          --json "$OUT/$S-$C${E:+-estimate}-$T.json" > /dev/null)
      done
    done
  done
done
