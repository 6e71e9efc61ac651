#!/bin/bash
# A whole CPU-preset attention run (5 rounds x 30 flights), twice per code: pair 1 this change first,
# then the filing (20ce6fe, defaults); pair 2 (PAIR=2) the filing first. Nothing else running.
set -u
OUT=/work/main/runs/round_fork
A="--attention models/attention_net.pt"
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/whole.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  echo "$(date -u +%T) end $name rc=$?" >> $OUT/whole.log
}
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) new $(git -C /work/main rev-parse --short HEAD)" >> $OUT/whole.log
NEW="--branch attention $A --width 200 --height 150 --attention-runtime onnxruntime-int8"
if [ "${PAIR:-1}" = 1 ]; then
  run run_new /work/main $NEW
  run run_filing /tmp/old --branch attention $A
else
  run run_filing_2 /tmp/old --branch attention $A
  run run_new_2 /work/main $NEW
fi
echo "$(date -u +%T) done" >> $OUT/whole.log
