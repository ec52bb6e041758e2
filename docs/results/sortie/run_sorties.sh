#!/bin/sh
# Whole sorties in two-process SITL (serve --sortie + sitl --ground-start, lockstep,
# MAVLink 2 over loopback UDP), one per controller and case, and the same flights started
# in the air (the RMSE baseline). Outcomes judged from the plant: sorties/*.json.
# Usage (from the repository root): sh docs/results/sortie/run_sorties.sh
set -u
out=docs/results/sortie/sorties
mkdir -p "$out"
port=14700
for scenario in track-A aperture; do
  for kind in mpc st-mpc zoro; do
    for case in nominal fig5; do
      dp=""
      [ "$case" = fig5 ] && dp="--dp 0.02 -0.02 0 0.05"
      for start in ground air; do
        [ "$scenario" = aperture ] && [ "$case" = fig5 ] && continue
        f="$out/$scenario-$kind-$case-$start.json"
        [ -s "$f" ] && continue
        gs=""; [ "$start" = ground ] && gs="--ground-start"
        port=$((port + 1))
        nice -n 10 flightctl sitl --scenario "$scenario" $gs --with-serve \
          --serve-controller "$kind" --lockstep $dp --connect "udpout:127.0.0.1:$port" \
          --json "$f" > "$out/$scenario-$kind-$case-$start.log" 2>&1
        echo "$f: exit $?"
      done
    done
  done
done
