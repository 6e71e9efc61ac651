#!/bin/bash
# Round 0 of the tracks, RGB and blind branches: the code at the filing (20ce6fe, defaults)
# against this change's, one after the other, nothing else running (as round_issue's sitting.sh).
set -u
OUT=/work/main/runs/round_fork
run() {  # name dir extra...
  local name=$1 dir=$2; shift 2
  echo "$(date -u +%T) start $name" >> $OUT/branches.log
  (cd $dir && PYTHONPATH=$dir python tools/train_controller.py --rounds 1 --workers 2 --out $OUT/$name "$@" > $OUT/$name.log 2>&1)
  echo "$(date -u +%T) end $name rc=$?" >> $OUT/branches.log
}
source /work/main/.venv/bin/activate
echo "filing $(git -C /tmp/old rev-parse --short HEAD) new $(git -C /work/main rev-parse --short HEAD)" >> $OUT/branches.log
run tracks_filing /tmp/old --branch tracks
run tracks_new /work/main --branch tracks
run image_filing /tmp/old --branch image
run image_new /work/main --branch image --width 80 --height 60
run none_filing /tmp/old --branch none
run none_new /work/main --branch none
echo "$(date -u +%T) done" >> $OUT/branches.log
