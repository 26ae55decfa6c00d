#!/usr/bin/env bash
# The whole test suite: install what is missing, check the format of every C++ source
# (deploy/check-format.sh), build the release and the sanitizer (debug, ASan + UBSan) presets
# (each build also checks the layering rule, docs/ARCHITECTURE.md), and run every test of both
# through ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install-deps.sh
bash deploy/check-format.sh
for preset in release debug; do
  bash deploy/build.sh "$preset"
  ctest --preset "$preset"
done
