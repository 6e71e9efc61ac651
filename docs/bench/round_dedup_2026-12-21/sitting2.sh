#!/bin/bash
# More pairs after sitting.sh, the same worktrees: attention now then the filing, RGB now then the
# filing (the first sitting ran attention filing-new and RGB new-filing, filing-new).
set -u
OUT=/work/main/runs/round_dedup
mkdir -p $OUT
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/sitting2.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --rounds 1 --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  local rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> $OUT/sitting2.log
}
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) new $(git -C /tmp/new rev-parse --short HEAD)" >> $OUT/sitting2.log
FAST="--width 200 --height 150 --attention-runtime onnxruntime-int8"
run attention_new_2 /tmp/new --branch attention --attention models/attention_net.pt $FAST
run attention_filing_2 /tmp/old --branch attention --attention models/attention_net.pt
run image_new_3 /tmp/new --branch image --width 80 --height 60
run image_filing_3 /tmp/old --branch image
echo "$(date -u +%T) done" >> $OUT/sitting2.log
