#!/bin/bash
# A whole CPU-preset attention run (5 rounds x 30 flights), the code at the issue's filing (20ce6fe,
# defaults, in /tmp/old) then today's with every lever; from /work/main, nothing else running.
set -u
OUT=/work/main/runs/round_issue
A="--attention models/attention_net.pt"
run() {
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/sitting.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  echo "$(date -u +%T) end $name rc=$?" >> $OUT/sitting.log
}
source /work/main/.venv/bin/activate
run run_attention_old /tmp/old --branch attention $A
run run_attention_new /work/main --branch attention $A --width 200 --height 150 --attention-runtime onnxruntime-int8
echo "$(date -u +%T) done 3" >> $OUT/sitting.log
