#!/usr/bin/env bash
# Quick start: install what is missing, build, and run the main job.
# Until the trainer exists (issue 4) the main job evaluates the `uniform` baseline on the default
# configuration and writes its summary and an episode log under runs/quickstart/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install-deps.sh
bash deploy/build.sh release
mkdir -p runs/quickstart
./build/release/learner/locus-eval --policy uniform --config deploy/configs/default.textproto \
  --episodes 300 --episode-log runs/quickstart/episodes.jsonl --json | tee runs/quickstart/eval.json
echo "quickstart: summary in runs/quickstart/eval.json, episode log in runs/quickstart/episodes.jsonl"
