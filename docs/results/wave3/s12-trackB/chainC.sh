#!/bin/sh
# track-B-yaw and track-A-yaw with estimation: this branch's defaults, then B-yaw from the base
sh run_subset.sh /work/wt/s12-trackb /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackByaw_new.jsonl '{"estimation.enabled": true}' track-B-yaw /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackByaw_points.json
sh run_subset.sh /work/wt/s12-trackb /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackAyaw_new.jsonl '{"estimation.enabled": true}' track-A-yaw /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackAyaw_points.json
FLIGHTCTL_CACHE_DIR=/work/cache/s12-trackb-base sh run_subset.sh /tmp/s12-trackb-base /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackByaw_base.jsonl '{"estimation.enabled": true}' track-B-yaw /work/wt/s12-trackb/docs/results/wave3/s12-trackB/trackByaw_points.json
