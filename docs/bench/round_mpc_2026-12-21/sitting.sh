#!/bin/bash
# One sitting, nothing else running, 2 workers: the code now (the MPC's Riccati solution, scalar
# linearisation and reference table) against the filing (20ce6fe, its defaults).
# RGB round 0 at 80x60 in bfloat16 (as in round_bf16_2026-12-21), two pairs, then whole tracks
# runs at the default 400x300 (as in round_small_2026-12-21), now then the filing.
set -u
OUT=/work/main/runs/round_mpc
mkdir -p $OUT
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/sitting.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  local rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> $OUT/sitting.log
}
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) new $(git -C /tmp/new rev-parse --short HEAD)" >> $OUT/sitting.log
NEW="--branch image --width 80 --height 60 --train-precision bfloat16 --rounds 1"
run image_bf16_1 /tmp/new $NEW
run image_filing_1 /tmp/old --branch image --rounds 1
run image_filing_2 /tmp/old --branch image --rounds 1
run image_bf16_2 /tmp/new $NEW
run trk_new /tmp/new --branch tracks
run trk_filing /tmp/old --branch tracks
echo "$(date -u +%T) done" >> $OUT/sitting.log
