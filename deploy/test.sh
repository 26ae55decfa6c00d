#!/usr/bin/env bash
# The whole test suite: install what is missing, build the release and the sanitizer (debug,
# ASan + UBSan) presets, and run every test of both through ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install-deps.sh
for preset in release debug; do
  bash deploy/build.sh "$preset"
  ctest --preset "$preset"
done
