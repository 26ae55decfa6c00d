#!/usr/bin/env bash
# Installs every Debian 12 package locus needs to build, test and run, and the packages named
# as arguments (deploy/fuzz.sh adds clang's). Idempotent: installs only what is missing (and runs
# `apt-get update` only then). Works as root or as a user with sudo.
# Usage: deploy/install-deps.sh [PACKAGE...]
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build pkg-config
  # DDS: Fast DDS 2.9, the IDL code generator, and the `fastdds` CLI (discovery server)
  libfastrtps-dev fastddsgen fastdds-tools
  # numerics (oneDNN: the float32 conv and linear kernels; its runtime libdnnl2 comes with it),
  # serialization, logging
  libeigen3-dev libdnnl-dev libprotobuf-dev protobuf-compiler libspdlog-dev libfmt-dev
  # CRC-32 of model files and checkpoints
  zlib1g-dev
  # command lines and JSON output
  libcli11-dev nlohmann-json3-dev
  # tests and benchmarks; clang-format for the format check (deploy/check-format.sh)
  libgtest-dev libgmock-dev libbenchmark-dev clang-format
  # network namespaces for the multi-host tests; nftables drops packets for the loss test where
  # the kernel has no netem
  iproute2 nftables
  # training curves as PNG (deploy/plot_run.sh)
  gnuplot-nox
  # episode replays as PNG and animated GIF (locus-eval --render)
  libcairo2-dev libgif-dev
  # the interoperability test: a Cyclone DDS client of locus's topics (tests/interop)
  cyclonedds-dev cyclonedds-tools
  # DDS Security keys, certificates and signed documents (deploy/security/make-certs.sh)
  openssl
  # data-parallel learner ranks (`mpirun -np R locus-learner`; docs/DISTRIBUTED.md)
  libopenmpi-dev openmpi-bin
  # a one-node Slurm for the test of deploy/slurm/train.sbatch (started by the test, as root)
  slurm-wlm munge
  # the Python module `import locus` (deploy/python): pybind11, the interpreter's headers, numpy
  pybind11-dev python3-dev python3-numpy
  # locus-monitor: its HTTP server and the charts of its page (the browser its test loads the page
  # in, chromium, is the test command's: deploy/test.sh)
  libcpp-httplib-dev libjs-chart.js
)
PACKAGES+=("$@")

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

if [ "$(id -u)" -eq 0 ]; then
  as_root=()
elif command -v sudo >/dev/null 2>&1; then
  as_root=(sudo)
else
  echo "install-deps: missing packages (${missing[*]}) and not root, and sudo is not available." >&2
  echo "install-deps: run this script as root, or install sudo." >&2
  exit 1
fi

echo "install-deps: installing ${missing[*]}"
"${as_root[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q
"${as_root[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
  "${missing[@]}"
