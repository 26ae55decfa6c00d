#!/bin/bash
# Issue 17 item 2: two-seed ablation rows on the curriculum's first stage (600k env steps).
cd /work/runs/abl
B=/work/main/build/release/learner
[ -f encoder.pb ] || nice $B/locus-learner pretrain-cae --config /work/main/deploy/configs/default.textproto --out encoder.pb > encoder.log 2>&1
run(){ [ -f $1/policy.pb ] && return; if [ -d $1 ]; then nice $B/locus-learner --serial --config $1.textproto --resume $1 > $1.log 2>&1; else nice $B/locus-learner --serial --config $1.textproto --out $1 > $1.log 2>&1; fi; }
# (The all-on rows are the 4-epoch runs of docs/runs/epochs: the same config, seeds and encoder.)
for v in nobelief noflags nocrit noobs; do
  run ${v}_s1 & run ${v}_s2 & wait
done
echo all-done > done.flag
