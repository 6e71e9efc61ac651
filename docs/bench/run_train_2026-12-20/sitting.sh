#!/bin/bash
# Issue 23: a whole CPU-preset DAgger run (5 rounds) before (4c645b4, /tmp/old, defaults) and after (every lever), one sitting.
PY=/work/main/.venv/bin/python
O=/work/main/runs/run_train
run() {
  name=$1; dir=$2; shift 2
  rm -rf $O/$name
  echo "$(date -u +%H:%M:%S) start $name" >> $O/sitting.log
  (cd $dir && PYTHONPATH=$dir $PY tools/train_controller.py --workers 2 --out $O/$name "$@" > $O/$name.log 2>&1)
  echo "$(date -u +%H:%M:%S) end $name rc=$?" >> $O/sitting.log
}
A="--branch attention --attention models/attention_net.pt"
run attention_old /tmp/old $A
run attention_levers_new /work/main $A --width 200 --height 150 --attention-runtime onnxruntime-int8
echo "$(date -u +%H:%M:%S) done" >> $O/sitting.log
