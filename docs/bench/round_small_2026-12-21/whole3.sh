#!/bin/bash
# Whole runs (the CPU preset's 5 rounds x 30 flights), one sitting, nothing else running, 2 workers:
# the code now (c25e7f5) and the filing (20ce6fe, its defaults). Tracks three ways (now at 200x150
# frames, the filing, now at 400x300), then attention (now at 200x150 with 8 bits, the filing).
set -u
OUT=/work/main/runs/round_small
mkdir -p $OUT
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/whole3.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  local rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> $OUT/whole3.log
}
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) new $(git -C /tmp/new rev-parse --short HEAD)" >> $OUT/whole3.log
run trk_small /tmp/new --branch tracks --width 200 --height 150
run trk_filing /tmp/old --branch tracks
run trk_new /tmp/new --branch tracks
run att_new /tmp/new --branch attention --attention models/attention_net.pt --width 200 --height 150 --attention-runtime onnxruntime-int8
run att_filing /tmp/old --branch attention --attention models/attention_net.pt
echo "$(date -u +%T) done" >> $OUT/whole3.log
