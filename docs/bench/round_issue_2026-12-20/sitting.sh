#!/bin/bash
# Round 0 of each branch, the code at the issue's filing (20ce6fe, defaults) against today's
# (every lever), one after the other, nothing else running. Run from /work/main.
set -u
OUT=/work/main/runs/round_issue
NEW=/work/main
OLD=/tmp/old
A="--attention models/attention_net.pt"
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/sitting.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --rounds 1 --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  echo "$(date -u +%T) end $name rc=$?" >> $OUT/sitting.log
}
source /work/main/.venv/bin/activate
echo "old $(git -C $OLD rev-parse --short HEAD) new $(git -C $NEW rev-parse --short HEAD)" >> $OUT/sitting.log
run attention_old $OLD --branch attention $A
run attention_new $NEW --branch attention $A --width 200 --height 150 --attention-runtime onnxruntime-int8
run tracks_old $OLD --branch tracks
run tracks_new $NEW --branch tracks
run image_old $OLD --branch image
run image_new $NEW --branch image --width 80 --height 60
run none_old $OLD --branch none
run none_new $NEW --branch none
echo "$(date -u +%T) done" >> $OUT/sitting.log
