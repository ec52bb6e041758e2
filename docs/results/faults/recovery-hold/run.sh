#!/bin/sh
# After a failsafe recovery: the base (which resumed the interrupted mission) against this
# tree (which holds where the vehicle is), on the plant's truth. Two processes, lockstep.
#   sh docs/results/faults/recovery-hold/run.sh BASE_TREE OUT_DIR
# BASE_TREE: e.g. `git -C /work/main archive 3f21d87 | tar -x -C /tmp/base`.
base=${1:?base tree}; out=${2:?out dir}
here=$(cd "$(dirname "$0")/../../../.." && pwd)
mkdir -p "$out"; out=$(cd "$out" && pwd)
for fault in stop:1.2:1.0 stop:2.0:0.6 nan:1.6:0.4 stop:1.2:3.1; do
  for v in base head; do
    tree=$here; [ $v = base ] && tree=$base
    tag=$v-$(echo $fault | tr ':' '_')
    (cd "$tree" && PYTHONPATH=$tree python -m flightctl.cli sitl --scenario track-A --lockstep --with-serve \
        --duration 8 --fault $fault --log "$out/$tag-plant.jsonl" \
        --serve-log "$out/$tag-serve.jsonl" --json "$out/$tag.json" > "$out/$tag.out" 2>&1)
    echo "== $v $fault"; python "$here/docs/results/faults/recovery-hold/judge.py" \
        "$out/$tag-plant.jsonl" "$out/$tag-serve.jsonl"
  done
done
