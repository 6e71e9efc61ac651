#!/bin/bash
# The attention pair again, in the order old, new, new, old (a drift of the host falls on both alike).
set -u
OUT=/work/main/runs/round_issue
A="--attention models/attention_net.pt"
run() {
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/sitting.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --rounds 1 --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  echo "$(date -u +%T) end $name rc=$?" >> $OUT/sitting.log
}
source /work/main/.venv/bin/activate
run attention_old_2 /tmp/old --branch attention $A
run attention_new_2 /work/main --branch attention $A --width 200 --height 150 --attention-runtime onnxruntime-int8
run attention_new_3 /work/main --branch attention $A --width 200 --height 150 --attention-runtime onnxruntime-int8
run attention_old_3 /tmp/old --branch attention $A
echo "$(date -u +%T) done 2" >> $OUT/sitting.log
