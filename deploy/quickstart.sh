#!/usr/bin/env bash
# Quick start: install what is missing, build, and run the main job: a local distributed training
# run on the quick config (deploy/configs/quick.textproto): the learner pre-trains the layout
# encoder, starts two locus-actor processes (shared-memory DDS, domain LOCUS_DOMAIN or 0) and
# trains PPO on their trajectories,
# then a greedy evaluation of the trained policy and of the `uniform` baseline on the same 300
# episodes, and the training curves as a PNG. Everything lands in runs/quickstart/.
# A run directory is never overwritten: an earlier quickstart run is moved aside first.
# It installs only what building and running this needs (deploy/install-deps.sh --main) and builds
# the programs alone in build/quickstart: the release preset without the tests (GoogleTest,
# Benchmark), the MPI learner ranks (Open MPI) and the Python module (pybind11). The test command
# (deploy/test.sh) installs the rest and builds everything in build/release and build/debug.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install-deps.sh --main
build=build/quickstart
cmake --preset release -B "$build" -DLOCUS_BUILD_TESTS=OFF -DLOCUS_MPI=OFF -DLOCUS_PYTHON=OFF \
  >/dev/null
cmake --build "$build" -j "$(nproc)"
bin=$build/learner
run=runs/quickstart
if [[ -e "$run" ]]; then
  old="$run.$(date +%Y%m%d-%H%M%S)"
  mv "$run" "$old"
  echo "quickstart: moved the previous run to $old"
fi
mkdir -p runs
"$bin/locus-learner" --config deploy/configs/quick.textproto --out "$run" --spawn-actors 2 \
  --domain "${LOCUS_DOMAIN:-0}"
for policy in model uniform; do
  if [[ $policy == model ]]; then args=(--model "$run/policy.pb"); else args=(--policy uniform --config deploy/configs/quick.textproto); fi
  "$bin/locus-eval" "${args[@]}" --episodes 300 --json >"$run/eval_$policy.json"
  "$bin/locus-eval" "${args[@]}" --episodes 300   # the same episodes, as a table
done
bash deploy/plot_run.sh "$run" >/dev/null
echo "quickstart: run in $run (policy.pb, train.csv, eval.csv, curves.png, eval_model.json, eval_uniform.json)"
