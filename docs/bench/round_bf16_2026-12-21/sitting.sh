#!/bin/bash
# RGB round 0, one sitting, nothing else running, 2 workers: the filing (20ce6fe, its defaults) and
# this change (bd29c1d) at 80x60 frames in float32 and with --train-precision bfloat16; order mixed.
set -u
OUT=/work/main/runs/round_bf16
mkdir -p $OUT
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/sitting.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --rounds 1 --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  local rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> $OUT/sitting.log
}
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) new $(git -C /tmp/new rev-parse --short HEAD)" >> $OUT/sitting.log
NEW="--branch image --width 80 --height 60"
run image_bf16_1 /tmp/new $NEW --train-precision bfloat16
run image_filing_1 /tmp/old --branch image
run image_f32_1 /tmp/new $NEW
run image_f32_2 /tmp/new $NEW
run image_bf16_2 /tmp/new $NEW --train-precision bfloat16
run image_filing_2 /tmp/old --branch image
run image_bf16_3 /tmp/new $NEW --train-precision bfloat16
run image_f32_3 /tmp/new $NEW
echo "$(date -u +%T) done" >> $OUT/sitting.log
