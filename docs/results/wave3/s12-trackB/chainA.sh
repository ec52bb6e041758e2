#!/bin/sh
T=/work/wt/s12-trackb
sh run_subset.sh $T /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackBx_model.jsonl '{"estimation.enabled": true, "estimation.first_sample_feedback": "model"}' track-B /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackB_worst_extra_points.json
sh run_subset.sh $T /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackBx_model_innov.jsonl '{"estimation.enabled": true, "estimation.first_sample_feedback": "model", "estimation.innovation_std": [1e-7, 3e-6, 5e-8, 2e-7]}' track-B /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackB_worst_extra_points.json
sh run_subset.sh $T /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackA_model_innov.jsonl '{"estimation.enabled": true, "estimation.first_sample_feedback": "model", "estimation.innovation_std": [1e-7, 3e-6, 5e-8, 2e-7]}' track-A /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackA_worst_points.json
sh run_subset.sh $T /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackA_model.jsonl '{"estimation.enabled": true, "estimation.first_sample_feedback": "model"}' track-A /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackA_worst_points.json
