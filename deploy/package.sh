#!/usr/bin/env bash
# Builds the Debian package for other machines: binaries for a stated x86-64 level, not for this
# CPU. Usage: deploy/package.sh [LEVEL]   LEVEL: x86-64-v3 (default: AVX2 and FMA, every x86-64
# CPU since 2013-2015), x86-64-v4 (AVX-512 clusters), x86-64-v2 or x86-64 (any x86-64 CPU).
# Writes build/package-LEVEL/locus_VERSION_amd64-LEVEL.deb and prints its path. The programs of
# the package check at start that the CPU has the level's extensions and name what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
level="${1:-x86-64-v3}"
case "$level" in
  x86-64 | x86-64-v2 | x86-64-v3 | x86-64-v4) ;;
  *) echo "package.sh: LEVEL is '$level'; it must be x86-64, x86-64-v2, x86-64-v3 or x86-64-v4" >&2
     exit 2 ;;
esac
dir="build/package-$level"
cmake -S . -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=Release -DLOCUS_ARCH="$level" \
  -DLOCUS_BUILD_TESTS=OFF >/dev/null
cmake --build "$dir" -j "$(nproc)"
(cd "$dir" && cpack -G DEB >/dev/null)
ls "$PWD/$dir"/locus_*.deb
