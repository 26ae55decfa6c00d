#!/bin/bash
# Greedy evaluation of the last checkpoints of each run: stage-1 problem and the SPEC problem, S = 1e9.
out=docs/runs/epochs/evals.csv
echo "run,ckpt,problem,scenario,success,timeouts,wrong_unreachable,wrong_absent,length,cost" > $out
for r in e5s1 e5s2 e4s1 e4s2; do
  for c in 100 110 120 130 140 149; do
    f=$r/checkpoints/ckpt-00000$c.pb
    for prob in stage1 spec; do
      cfgarg="--config $r/config.textproto"; [ $prob = stage1 ] && cfgarg="--config eval_stage1.textproto"
      for s in reachable unreachable absent; do
        ./locus-eval --model $f $cfgarg --scenario $s --strength 1e9 --episodes 1000 --seed 20261217 --json 2>/dev/null | python3 -c "
import json,sys; d=json.load(sys.stdin)['overall']
print('$r,$c,$prob,$s,%s,%s,%s,%s,%s,%s'%(d['success_rate'],d['timeouts'],d.get('wrong_unreachable_flags'),d.get('wrong_absent_flags'),d['mean_length'],d['mean_cost']))" >> $out
      done
    done
  done
done
echo done >> /dev/null
