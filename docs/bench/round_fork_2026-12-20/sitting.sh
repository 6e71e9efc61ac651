#!/bin/bash
# Round 0 of the attention branch: the code at the filing (20ce6fe, defaults), the code
# before this change (e0ebeb2, every earlier lever) and this change's, three times each, the
# order rotated (filing-prev-new, prev-new-filing, new-filing-prev), nothing else running.
# Run from /work/main with git worktrees at /tmp/old (20ce6fe) and /tmp/prev (e0ebeb2).
set -u
OUT=/work/main/runs/round_fork
NEW=/work/main
A="--attention models/attention_net.pt"
FAST="--width 200 --height 150 --attention-runtime onnxruntime-int8"
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/sitting.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --rounds 1 --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  echo "$(date -u +%T) end $name rc=$?" >> $OUT/sitting.log
}
filing() { run filing_$1 /tmp/old --branch attention $A; }
prev() { run prev_$1 /tmp/prev --branch attention $A $FAST; }
new() { run new_$1 $NEW --branch attention $A $FAST; }
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) prev $(git -C /tmp/prev rev-parse --short HEAD) new $(git -C $NEW rev-parse --short HEAD)" >> $OUT/sitting.log
filing 1; prev 1; new 1
prev 2; new 2; filing 2
new 3; filing 3; prev 3
echo "$(date -u +%T) done" >> $OUT/sitting.log
