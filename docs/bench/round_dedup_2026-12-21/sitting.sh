#!/bin/bash
# Round 0 of the tracks, RGB and attention branches: the code at the filing (20ce6fe, its
# defaults), the last stop's (5d6c6d3) and this change's (each distinct frame once in training, the
# image branch channels-last), one after the other, nothing else running, the order rotated.
# Expects worktrees at /tmp/old (20ce6fe), /tmp/prev (5d6c6d3) and /tmp/new (this change).
set -u
OUT=/work/main/runs/round_dedup
mkdir -p $OUT
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/sitting.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --rounds 1 --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  local rc=$?  # (as recorded in sitting.log, this sitting's script echoed $? after $(date), always 0)
  echo "$(date -u +%T) end $name rc=$rc" >> $OUT/sitting.log
}
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) prev $(git -C /tmp/prev rev-parse --short HEAD) new $(git -C /tmp/new rev-parse --short HEAD)" >> $OUT/sitting.log
FAST="--width 200 --height 150 --attention-runtime onnxruntime-int8"
run tracks_filing_1 /tmp/old --branch tracks
run tracks_new_1 /tmp/new --branch tracks
run tracks_prev_1 /tmp/prev --branch tracks
run image_new_1 /tmp/new --branch image --width 80 --height 60
run image_filing_1 /tmp/old --branch image
run image_prev_1 /tmp/prev --branch image --width 80 --height 60
run tracks_new_2 /tmp/new --branch tracks
run tracks_filing_2 /tmp/old --branch tracks
run image_filing_2 /tmp/old --branch image
run image_new_2 /tmp/new --branch image --width 80 --height 60
run attention_filing_1 /tmp/old --branch attention --attention models/attention_net.pt
run attention_new_1 /tmp/new --branch attention --attention models/attention_net.pt $FAST
echo "$(date -u +%T) done" >> $OUT/sitting.log
