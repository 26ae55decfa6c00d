#!/usr/bin/env bash
# The whole test suite: install what is missing, check the format of every C++ source
# (deploy/check-format.sh), that no function of the libraries passes 120 lines
# (deploy/check-function-length.py) and that no text file names a path of one machine
# (deploy/check-paths.sh), build the release and the sanitizer (debug, ASan + UBSan) presets
# (each build also checks the layering rule, docs/ARCHITECTURE.md), run every test of both
# through ctest, then fuzz each parser that takes outside input for a short time
# (deploy/fuzz.sh: a clang build of the libFuzzer targets, ASan + UBSan, 10 s per target).
# It installs every package (deploy/install-deps.sh without --main): the quick start's and the
# rest (the tests' libraries, MPI, Slurm, Cyclone DDS, the Python module's and the model reader's,
# Chromium for the monitor's browser test, debootstrap for the package's clean-root test).
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install-deps.sh
bash deploy/check-format.sh
python3 deploy/check-function-length.py
bash deploy/check-paths.sh
for preset in release debug; do
  bash deploy/build.sh "$preset"
  ctest --preset "$preset"
done
bash deploy/fuzz.sh 10
