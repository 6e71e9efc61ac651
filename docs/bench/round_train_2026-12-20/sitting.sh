#!/bin/bash
# Issue 23: DAgger round 0 before (old = 4c645b4, in /tmp/old) and after the training levers, one sitting.
PY=/work/main/.venv/bin/python
O=/work/main/runs/round_train
run() {  # name, code dir, args...
  name=$1; dir=$2; shift 2
  rm -rf $O/$name
  echo "$(date -u +%H:%M:%S) start $name" >> $O/sitting.log
  (cd $dir && PYTHONPATH=$dir $PY tools/train_controller.py --rounds 1 --workers 2 --out $O/$name "$@" > $O/$name.log 2>&1)
  echo "$(date -u +%H:%M:%S) end $name rc=$?" >> $O/sitting.log
}
A="--branch attention --attention models/attention_net.pt"
L="--width 200 --height 150 --attention-runtime onnxruntime-int8"
run attention_old /tmp/old $A
run attention_new /work/main $A
run attention_levers_old /tmp/old $A $L
run attention_levers_new /work/main $A $L
run none_old /tmp/old --branch none
run none_new /work/main --branch none
run tracks_old /tmp/old --branch tracks
run tracks_new /work/main --branch tracks
echo "$(date -u +%H:%M:%S) done" >> $O/sitting.log
