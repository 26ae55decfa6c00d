#!/usr/bin/env bash
# When the world differs from the agents' model (docs/TRAINING.md, "When the world differs"):
# for METHOD (locus-eval's arguments, e.g. `--policy bayes` or `--model models/default/policy.pb`)
# on the problem of CONFIG, one line per world: the nominal one, and one of attenuation_mu,
# detector_k or background_cpm scaled by 0.5, 0.8, 1.2 or 1.5, all at S = 1e9; then sources of
# 3e7 and 3e9; then the agents' map of the obstacles with 5% or 10% of the obstacle cells
# missing, or that many added (env.assumed.map_missing / map_added; the world's map is CONFIG's).
# In every world the agents assume CONFIG's own constants and strengths
# [1e8, 5e8, 1e9] (env.assumed). Each line: success % / mean length / mean cost / wrong "no
# target" flags / wrong "unreachable" flags / time-outs per scenario, EPISODES boards each.
# Usage: deploy/eval_robustness.sh CONFIG EPISODES SEED METHOD...
# LOCUS_ROWS=REGEX runs only the worlds whose names match (e.g. '^map_' or '^nominal$').
set -euo pipefail
cd "$(dirname "$0")/.."
config="$1" episodes="$2" seed="$3"
shift 3
eval_bin="${LOCUS_EVAL:-build/release/learner/locus-eval}"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
# A world: CONFIG with FIELD scaled by FACTOR (none: nominal), and the agents' nominal model.
world() {
  /usr/bin/python3 - "$config" "$dir/$1.textproto" "${2:-}" "${3:-1}" <<'PY'
import re, sys
src, out, field, factor = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
text = open(src).read()
def value(name):
    return float(re.search(r'^  %s: (\S+)$' % name, text, re.M).group(1))
nominal = {f: value(f) for f in ("attenuation_mu", "detector_k", "background_cpm")}
map_error = ""
if field.startswith("map_"):
    map_error = " %s: %r" % (field, factor)
elif field:
    text = re.sub(r'^  %s: .*$' % field, '  %s: %r' % (field, nominal[field] * factor), text,
                  count=1, flags=re.M)
assumed = ("  assumed { attenuation_mu: %r detector_k: %r background_cpm: %r "
           "strength_values: [1e8, 5e8, 1e9]%s }\n" % (tuple(nominal[f] for f in
           ("attenuation_mu", "detector_k", "background_cpm")) + (map_error,)))
text = re.sub(r'^env \{\n', 'env {\n' + assumed, text, count=1, flags=re.M)
open(out, "w").write(text)
PY
}
method=("$@")
world nominal
rows=("nominal $dir/nominal.textproto 1e9")
for field in attenuation_mu detector_k background_cpm; do
  for factor in 0.5 0.8 1.2 1.5; do
    world "${field}_x$factor" "$field" "$factor"
    rows+=("${field}_x$factor $dir/${field}_x$factor.textproto 1e9")
  done
done
rows+=("strength $dir/nominal.textproto 3e7" "strength $dir/nominal.textproto 3e9")
for field in map_missing map_added; do
  for fraction in 0.05 0.1; do
    world "${field}_$fraction" "$field" "$fraction"
    rows+=("${field}_$fraction $dir/${field}_$fraction.textproto 1e9")
  done
done
for r in "${rows[@]}"; do
  read -r name cfg strength <<<"$r"
  [[ -n "${LOCUS_ROWS:-}" && ! "$name" =~ ${LOCUS_ROWS} ]] && continue
  line="$name S=$strength"
  for sc in reachable unreachable absent; do
    line+=" $sc=$("$eval_bin" "${method[@]}" --config "$cfg" --episodes "$episodes" \
      --seed "$seed" --scenario "$sc" --strength "$strength" --json 2>/dev/null |
      /usr/bin/python3 -c '
import json, sys
d = json.load(sys.stdin)["overall"]
print("%.1f/%.1f/%.1f/%d/%d/%d" % (100 * d["success_rate"], d["mean_length"], d["mean_cost"],
      d["wrong_absent_flags"], d["wrong_unreachable_flags"], d["timeouts"]))')"
  done
  echo "$line"
done
