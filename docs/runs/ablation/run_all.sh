#!/bin/bash
# Issue 17 item 2: two-seed ablation rows on the curriculum's first stage (600k env steps).
# Run from anywhere: it works in the repository root, and the runs go to runs/abl/ (not tracked).
# (First run 2026-12-22 in a directory outside the repository; made repository-relative since.)
cd "$(dirname "$0")/../../.."
D=runs/abl; C=docs/runs/ablation; B=build/release/learner
mkdir -p $D
[ -f $D/encoder.pb ] || nice $B/locus-learner pretrain-cae --config deploy/configs/default.textproto --out $D/encoder.pb > $D/encoder.log 2>&1
run(){ [ -f $D/$1/policy.pb ] && return; if [ -d $D/$1 ]; then nice $B/locus-learner --serial --config $C/$1.textproto --resume $D/$1 > $D/$1.log 2>&1; else nice $B/locus-learner --serial --config $C/$1.textproto --out $D/$1 > $D/$1.log 2>&1; fi; }
# (The all-on rows are the 4-epoch runs of docs/runs/epochs: the same config, seeds and encoder.)
for v in nobelief noflags nocrit noobs; do
  run ${v}_s1 & run ${v}_s2 & wait
done
echo all-done > $D/done.flag
