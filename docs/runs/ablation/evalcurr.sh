#!/bin/bash
# The curriculum row: greedy on the SPEC problem at S = 1e9 for every tenth checkpoint (500
# reachable boards, seed 4242) and for the last six (1000 boards per scenario, seed 20261217).
# Run from anywhere: it works in the repository root on the runs in runs/abl/ and writes its CSVs
# there. (Written 2026-12-22 for a directory outside the repository; made repository-relative.)
cd "$(dirname "$0")/../../.."
D=runs/abl; E=build/release/learner/locus-eval
[ -f $D/curve_curr.csv ] || echo "run,update,env_steps,success,timeouts,wrong_flags,length" > $D/curve_curr.csv
[ -f $D/evals_curr.csv ] || echo "run,ckpt,problem,scenario,success,timeouts,wrong_unreachable,wrong_absent,length,cost" > $D/evals_curr.csv
r=$1
grep -v curriculum docs/runs/ablation/$r.textproto > $D/spec_$r.textproto
for f in $D/$r/checkpoints/ckpt-*.pb; do
  u=$((10#$(basename $f .pb | sed 's/ckpt-//')))
  nice $E --model $f --config $D/spec_$r.textproto --scenario reachable --strength 1e9 --episodes 500 --seed 4242 --json 2>/dev/null | python3 -c "
import json,sys; d=json.load(sys.stdin)['overall']
print('$r,$u,%d,%s,%s,%s,%s'%($u*4032,d['success_rate'],d['timeouts'],d.get('wrong_unreachable_flags',0)+d.get('wrong_absent_flags',0),d['mean_length']))" >> $D/curve_curr.csv
done
last=$(ls $D/$r/checkpoints | tail -6 | sed 's/ckpt-0*//; s/.pb//')
for c in $last; do
  f=$(printf "$D/$r/checkpoints/ckpt-%08d.pb" $c)
  for s in reachable unreachable absent; do
    nice $E --model $f --config $D/spec_$r.textproto --scenario $s --strength 1e9 --episodes 1000 --seed 20261217 --json 2>/dev/null | python3 -c "
import json,sys; d=json.load(sys.stdin)['overall']
print('$r,$c,spec,$s,%s,%s,%s,%s,%s,%s'%(d['success_rate'],d['timeouts'],d.get('wrong_unreachable_flags'),d.get('wrong_absent_flags'),d['mean_length'],d['mean_cost']))" >> $D/evals_curr.csv
  done
done
