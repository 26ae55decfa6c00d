#!/bin/bash
# Greedy stage-1 reachable success of every checkpoint (500 episodes, S = 1e9): the learning curve per env step.
out=docs/runs/epochs/curve.csv
echo "run,update,env_steps,success,timeouts,wrong_flags,length" > $out
for r in e5s1 e5s2 e4s1 e4s2; do
  for f in $r/checkpoints/ckpt-*.pb; do
    u=$((10#$(basename $f .pb | sed 's/ckpt-//')))
    ./locus-eval --model $f --config eval_stage1.textproto --scenario reachable --strength 1e9 --episodes 500 --seed 4242 --json 2>/dev/null | python3 -c "
import json,sys; d=json.load(sys.stdin)['overall']
print('$r,$u,%d,%s,%s,%s,%s'%($u*4032,d['success_rate'],d['timeouts'],d.get('wrong_unreachable_flags',0)+d.get('wrong_absent_flags',0),d['mean_length']))" >> $out
  done
done
echo done > /dev/null
