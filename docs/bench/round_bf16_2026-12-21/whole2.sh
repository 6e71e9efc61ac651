#!/bin/bash
# Whole runs (the CPU preset's 5 rounds x 30 flights), one sitting, nothing else running, 2 workers: this
# change (83a2746: validation subset; RGB with --train-precision bfloat16) and the filing (20ce6fe, its
# defaults), attention then RGB, each pair new first.
set -u
OUT=/work/main/runs/round_bf16
mkdir -p $OUT
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/whole2.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  local rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> $OUT/whole2.log
}
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) new $(git -C /tmp/new rev-parse --short HEAD)" >> $OUT/whole2.log
run att_new /tmp/new --branch attention --attention models/attention_net.pt --width 200 --height 150 --attention-runtime onnxruntime-int8
run att_filing /tmp/old --branch attention --attention models/attention_net.pt
run rgb_new /tmp/new --branch image --width 80 --height 60 --train-precision bfloat16
run rgb_filing /tmp/old --branch image
echo "$(date -u +%T) done" >> $OUT/whole2.log
