#!/usr/bin/env bash
# Installs the Debian 12 packages locus needs, and the packages named as arguments (deploy/fuzz.sh
# adds clang's). Two sets:
#   --main: what building and running the main job needs (the quick start, deploy/quickstart.sh:
#           the programs, a distributed training run with spawned actors, evaluation, the curves);
#   default (no --main): those and the rest, what the test command (deploy/test.sh) needs: the
#           tests and the format check, the data-parallel learner ranks (MPI), the one-node Slurm,
#           the cluster's discovery server, the Python module, the interoperability test's
#           Cyclone DDS, the monitor's browser test, the clean-root package test.
# Idempotent: installs only what is missing (and runs `apt-get update` only then). Works as root
# or as a user with sudo.
# Usage: deploy/install-deps.sh [--main] [PACKAGE...]
set -euo pipefail

MAIN=(
  # toolchain
  build-essential cmake ninja-build pkg-config
  # DDS: Fast DDS 2.9 and the IDL code generator
  libfastrtps-dev fastddsgen
  # numerics (oneDNN: the float32 conv and linear kernels; its runtime libdnnl2 comes with it),
  # serialization, logging
  libeigen3-dev libdnnl-dev libprotobuf-dev protobuf-compiler libspdlog-dev libfmt-dev
  # CRC-32 of model files and checkpoints
  zlib1g-dev
  # command lines and JSON output
  libcli11-dev nlohmann-json3-dev
  # training curves as PNG (deploy/plot_run.sh)
  gnuplot-nox
  # episode replays as PNG and animated GIF (locus-eval --render)
  libcairo2-dev libgif-dev
  # locus-monitor (built with every program): its HTTP server and the charts of its page
  libcpp-httplib-dev libjs-chart.js
)
REST=(
  # the `fastdds` CLI (the discovery server of multi-host runs, deploy/cluster)
  fastdds-tools
  # tests and benchmarks; clang-format for the format check (deploy/check-format.sh)
  libgtest-dev libgmock-dev libbenchmark-dev clang-format
  # network namespaces for the multi-host tests; nftables drops packets for the loss test where
  # the kernel has no netem
  iproute2 nftables
  # the interoperability test: a Cyclone DDS client of locus's topics (tests/interop)
  cyclonedds-dev cyclonedds-tools
  # DDS Security keys, certificates and signed documents (deploy/security/make-certs.sh)
  openssl
  # data-parallel learner ranks (`mpirun -np R locus-learner`; docs/DISTRIBUTED.md)
  libopenmpi-dev openmpi-bin
  # a one-node Slurm for the test of deploy/slurm/train.sbatch (started by the test, as root)
  slurm-wlm munge
  # the Python module `import locus` (deploy/python): pybind11, the interpreter's headers, numpy;
  # protobuf for Python: the model reader deploy/locus_model.py (numpy and protobuf; its test
  # compares it with locus-eval model-forward)
  pybind11-dev python3-dev python3-numpy python3-protobuf
  # the browser the monitor's test loads its pages in
  chromium
  # the clean-root test of the .deb (tests/install): a minimal Debian 12 root to install it into
  debootstrap
)

if [[ "${1:-}" == "--main" ]]; then
  shift
  PACKAGES=("${MAIN[@]}")
else
  PACKAGES=("${MAIN[@]}" "${REST[@]}")
fi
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
