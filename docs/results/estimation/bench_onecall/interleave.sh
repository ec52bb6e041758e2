#!/bin/bash
# Estimator cost before/after, interleaved in one session:
#   OLD=checkout-of-the-old-commit NEW=checkout-of-the-new-one OUT=dir sh interleave.sh
# (each round: `flightctl bench --scenario track-A --controllers mpc,st-mpc,zoro --estimate
# --repeat 1` from OLD, then from NEW; JSON per run, the tables in OUT/log.txt)
for r in 1 2 3; do
  for v in old new; do
    if [ $v = old ]; then T=$OLD; else T=$NEW; fi
    echo "== $v round $r $(uptime)" >> "$OUT/log.txt"
    (cd "$T" && PYTHONPATH=$T python -m flightctl.cli bench --scenario track-A \
      --controllers mpc,st-mpc,zoro --estimate --repeat 1 --json "$OUT/${v}_$r.json" \
      >> "$OUT/log.txt" 2>&1)
  done
done
echo "== done $(uptime)" >> "$OUT/log.txt"
