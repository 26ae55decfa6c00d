#!/usr/bin/env bash
# Evaluates a trained team the way models/*/eval.json reports it: greedy episodes of each
# scenario (reachable, unreachable, absent) at each source strength S of the paper's grid
# (1e8, 5e8, 1e9), the sampled (stochastic) policy at S = 1e9, and the `uniform` lawnmower on
# reachable at each S for comparison, all on
# the run's config and the same evaluation seed, so both play the same boards. Prints one JSON
# object.
# Usage: deploy/eval_team.sh MODEL.pb CONFIG.textproto [EPISODES (1000)] [SEED (20261217)] > eval.json
#   CONFIG: the config the model was trained with (RUN_DIR/config.textproto).
# Needs a built locus-eval (deploy/build.sh); LOCUS_EVAL overrides its path.
set -euo pipefail
usage="usage: eval_team.sh MODEL.pb CONFIG.textproto [EPISODES] [SEED]"
model="${1:?$usage}"
config="${2:?$usage}"
episodes="${3:-1000}"
seed="${4:-20261217}"
[[ -f "$model" ]] || { echo "eval_team.sh: no such model file: $model" >&2; exit 2; }
[[ -f "$config" ]] || { echo "eval_team.sh: no such config file: $config" >&2; exit 2; }
here="$(cd "$(dirname "$0")/.." && pwd)"
eval_bin="${LOCUS_EVAL:-$here/build/release/learner/locus-eval}"
[[ -x "$eval_bin" ]] || { echo "eval_team.sh: $eval_bin is not built (deploy/build.sh)" >&2; exit 2; }

run() { "$eval_bin" "$@" --episodes "$episodes" --seed "$seed" --json; }
printf '{\n"model": "%s",\n"config": "%s",\n"episodes_per_cell": %s,\n"seed": %s,\n"greedy": {\n' \
  "$model" "$config" "$episodes" "$seed"
first=1
for s in 1e8 5e8 1e9; do
  for scenario in reachable unreachable absent; do
    [[ $first == 1 ]] || printf ',\n'
    first=0
    printf '"S=%s %s": ' "$s" "$scenario"
    run --model "$model" --config "$config" --scenario "$scenario" --strength "$s"
  done
done
printf '},\n"sampled_S=1e9": {\n'
# The stochastic policy (what training plays) at S = 1e9, for the gap to the greedy one.
first=1
for scenario in reachable unreachable absent; do
  [[ $first == 1 ]] || printf ',\n'
  first=0
  printf '"%s": ' "$scenario"
  run --model "$model" --config "$config" --scenario "$scenario" --strength 1e9 --sample
done
printf '},\n"uniform": {\n'
first=1
for s in 1e8 5e8 1e9; do
  [[ $first == 1 ]] || printf ',\n'
  first=0
  printf '"S=%s reachable": ' "$s"
  run --policy uniform --config "$config" --scenario reachable --strength "$s"
done
printf '}\n}\n'
