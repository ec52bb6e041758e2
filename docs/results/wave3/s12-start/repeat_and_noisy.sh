#!/bin/bash
# (1) base e4c643f's own run-to-run spread: track-A and track-B sims again (two more each);
# (2) the default noisy flights (the joint filter, start off by default in both trees): the
#     20-flight NEES set on track-B with '{}' from base and from the branch.
cd /tmp && . /work/venv/bin/activate
BR=/work/wt/s12-start; BASE=/tmp/s12-start-base; S=$BR/docs/results/wave3/s11-start
for sc in track-A track-B; do for rep in 2 3; do
  (cd $BASE && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=/work/cache/s12-start-base nice -n 5 python -m flightctl.cli sim \
     --scenario $sc --controller st-mpc --dp 0.03 -0.02 0.01 0.1 --estimate -q --json /tmp/s12-sims/sim_${sc}_base$rep.json > /dev/null 2>&1)
done; done
N='[0.002, 0.01, 0.001, 0.01]'
(cd $BASE && PYTHONPATH=$BASE FLIGHTCTL_CACHE_DIR=/work/cache/s12-start-base nice -n 5 python $BASE/docs/results/wave3/s11-start/nees_short.py /tmp/s12-nees_B_base_default.jsonl track-B st-mpc prior:20:1 '{}' "$N")
(cd $BR && PYTHONPATH=$BR FLIGHTCTL_CACHE_DIR=/work/cache/s12-start nice -n 5 python $S/nees_short.py /tmp/s12-nees_B_branch_default.jsonl track-B st-mpc prior:20:1 '{}' "$N")
echo done $(date -u)
