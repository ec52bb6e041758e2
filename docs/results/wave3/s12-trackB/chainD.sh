#!/bin/sh
# aperture N = 35 with estimation, this branch's defaults, ST-MPC: 8 points (heavy corners first)
KINDS=st-mpc sh run_subset.sh /work/wt/s12-trackb /work/wt/s12-trackb/docs/results/wave3/s12-trackB/ap35_002_new.jsonl '{"estimation.enabled": true, "horizon": 35, "weights.velocity": 0.02}' aperture /work/wt/s12-trackb/docs/results/wave3/s12-trackB/aperture_n35_points.json
KINDS=st-mpc sh run_subset.sh /work/wt/s12-trackb /work/wt/s12-trackb/docs/results/wave3/s12-trackB/ap35_005_new.jsonl '{"estimation.enabled": true, "horizon": 35, "weights.velocity": 0.05}' aperture /work/wt/s12-trackb/docs/results/wave3/s12-trackB/aperture_n35_points.json
