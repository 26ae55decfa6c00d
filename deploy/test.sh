#!/usr/bin/env bash
# The whole test suite: install what is missing, check the format of every C++ source
# (deploy/check-format.sh), build the release and the sanitizer (debug, ASan + UBSan) presets
# (each build also checks the layering rule, docs/ARCHITECTURE.md), run every test of both
# through ctest, then fuzz each parser that takes outside input for a short time
# (deploy/fuzz.sh: a clang build of the libFuzzer targets, ASan + UBSan, 10 s per target).
set -euo pipefail
cd "$(dirname "$0")/.."
# The test suite's own: the browser the monitor's test loads its pages in.
bash deploy/install-deps.sh chromium
bash deploy/check-format.sh
for preset in release debug; do
  bash deploy/build.sh "$preset"
  ctest --preset "$preset"
done
bash deploy/fuzz.sh 10
