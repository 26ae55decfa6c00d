#!/usr/bin/env bash
# Fuzzes the parsers that take outside input (tests/fuzz): a config file, a model file, a
# trajectory chunk off DDS, and what a live agent takes (observations, weights). Builds the
# libFuzzer targets with clang, ASan and UBSan in build/fuzz and runs each for SECONDS (default
# 60) from its seed corpus (tests/fuzz/corpus/TARGET, copied to build/fuzz/corpus so that what
# the fuzzer adds stays out of the tree). A crash, a sanitizer report, a leak or an allocation
# over 2 GB is a finding: its input goes to build/fuzz/findings/ and the script exits 1.
# Usage: deploy/fuzz.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-60}"
case "$secs" in '' | *[!0-9]*) echo "fuzz.sh: SECONDS is '$secs'; it must be a whole number" >&2
                                 exit 2 ;; esac
bash deploy/install-deps.sh clang libclang-rt-14-dev libomp-dev
CC=clang CXX=clang++ cmake -S . -B build/fuzz -G Ninja -DCMAKE_BUILD_TYPE=Debug \
  -DLOCUS_SANITIZE=ON -DLOCUS_FUZZ=ON -DLOCUS_ARCH=x86-64 -DLOCUS_BUILD_TESTS=OFF -DLOCUS_PCH=OFF \
  -DLOCUS_MPI=OFF -DCMAKE_UNITY_BUILD=ON "-DCMAKE_CXX_FLAGS_DEBUG=-g1 -O1" -DCMAKE_CXX_FLAGS=-fsanitize=fuzzer-no-link \
  >/dev/null
targets=(fuzz_config fuzz_model_file fuzz_chunk fuzz_agent fuzz_status)
cmake --build build/fuzz -j "$(nproc)" --target "${targets[@]}"
findings=build/fuzz/findings
mkdir -p "$findings"
status=0
for t in "${targets[@]}"; do
  work="build/fuzz/corpus/$t"
  mkdir -p "$work"
  cp -n tests/fuzz/corpus/"$t"/* "$work"/ 2>/dev/null || true
  log="build/fuzz/$t.log"
  if build/fuzz/tests/fuzz/"$t" -max_total_time="$secs" -rss_limit_mb=2048 \
       -artifact_prefix="$findings/$t-" -print_final_stats=1 "$work" >"$log" 2>&1; then
    result=ok
  else
    result="FINDING (see $log and $findings/)"
    status=1
    tail -n 60 "$log" >&2
  fi
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*' || echo 0)
  echo "fuzz.sh: $t: $runs inputs in ${secs} s, coverage $cov edges, corpus $(ls "$work" | wc -l) files: $result"
done
exit "$status"
