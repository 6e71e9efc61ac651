#!/bin/bash
# A whole CPU-preset attention run (5 rounds x 30 flights): this change (the /tmp/new worktree)
# then the code at the filing (/tmp/old, 20ce6fe, defaults), one after the other, nothing else running.
set -u
OUT=/work/main/runs/round_dedup
mkdir -p $OUT
A="--attention models/attention_net.pt"
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/whole.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  local rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> $OUT/whole.log
}
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) new $(git -C /tmp/new rev-parse --short HEAD)" >> $OUT/whole.log
run run_new /tmp/new --branch attention $A --width 200 --height 150 --attention-runtime onnxruntime-int8
run run_filing /tmp/old --branch attention $A
echo "$(date -u +%T) done" >> $OUT/whole.log
