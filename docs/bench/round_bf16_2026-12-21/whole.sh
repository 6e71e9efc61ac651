#!/bin/bash
# Whole RGB runs (the CPU preset's 5 rounds x 30 flights), one sitting, nothing else running, 2 workers:
# this change with --train-precision bfloat16, the filing (20ce6fe, its defaults), this change in float32.
set -u
OUT=/work/main/runs/round_bf16
mkdir -p $OUT
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/whole.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  local rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> $OUT/whole.log
}
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) new $(git -C /tmp/new rev-parse --short HEAD)" >> $OUT/whole.log
NEW="--branch image --width 80 --height 60"
run run_bf16 /tmp/new $NEW --train-precision bfloat16
run run_filing /tmp/old --branch image
run run_f32 /tmp/new $NEW
echo "$(date -u +%T) done" >> $OUT/whole.log
