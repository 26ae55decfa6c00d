#!/bin/bash
# Greedy evaluation of one ablation run ($1): every tenth checkpoint on 500 reachable stage-1
# boards at S = 1e9 (seed 4242), and the last six checkpoints on 1000 boards per scenario
# (seed 20261217) on the stage-1 problem and on the SPEC problem. Appends to curve.csv, evals.csv.
# Run from anywhere: it works in the repository root on the runs of run_all.sh in runs/abl/, and
# writes its CSVs there. (First run 2026-12-22 outside the repository; made repository-relative.)
cd "$(dirname "$0")/../../.."
D=runs/abl; r=$1; E=build/release/learner/locus-eval
# The run's config with the stage-1 problem (10 x 10 playable, at most 2 pieces).
sed -e 's/  max_obstacles: 6/  max_obstacles: 2\n  playable_size: 10/' docs/runs/ablation/$r.textproto | grep -v curriculum > $D/stage1_$r.textproto
[ -f $D/curve.csv ] || echo "run,update,env_steps,success,timeouts,wrong_flags,length" > $D/curve.csv
[ -f $D/evals.csv ] || echo "run,ckpt,problem,scenario,success,timeouts,wrong_unreachable,wrong_absent,length,cost" > $D/evals.csv
for f in $D/$r/checkpoints/ckpt-*.pb; do
  u=$((10#$(basename $f .pb | sed 's/ckpt-//')))
  nice $E --model $f --config $D/stage1_$r.textproto --scenario reachable --strength 1e9 --episodes 500 --seed 4242 --json 2>/dev/null | python3 -c "
import json,sys; d=json.load(sys.stdin)['overall']
print('$r,$u,%d,%s,%s,%s,%s'%($u*4032,d['success_rate'],d['timeouts'],d.get('wrong_unreachable_flags',0)+d.get('wrong_absent_flags',0),d['mean_length']))" >> $D/curve.csv
done
for c in 100 110 120 130 140 149; do
  f=$D/$r/checkpoints/ckpt-00000$c.pb
  for prob in stage1 spec; do
    cfg=docs/runs/ablation/$r.textproto; [ $prob = stage1 ] && cfg=$D/stage1_$r.textproto
    for s in reachable unreachable absent; do
      nice $E --model $f --config $cfg --scenario $s --strength 1e9 --episodes 1000 --seed 20261217 --json 2>/dev/null | python3 -c "
import json,sys; d=json.load(sys.stdin)['overall']
print('$r,$c,$prob,$s,%s,%s,%s,%s,%s,%s'%(d['success_rate'],d['timeouts'],d.get('wrong_unreachable_flags'),d.get('wrong_absent_flags'),d['mean_length'],d['mean_cost']))" >> $D/evals.csv
    done
  done
done
