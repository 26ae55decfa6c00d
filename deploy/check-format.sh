#!/usr/bin/env bash
# Checks that every C++ source of the project is formatted as .clang-format says (Google style,
# 100 columns), with Debian 12's clang-format 14. Usage: deploy/check-format.sh [--fix]
# (--fix rewrites the files in place instead of failing). deploy/test.sh runs the check.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v clang-format >/dev/null 2>&1; then
  echo "check-format: clang-format is not installed (bash deploy/install-deps.sh installs it)" >&2
  exit 1
fi
mapfile -t files < <(find common env idl actor learner tests deploy/python \( -name '*.h' -o -name '*.cc' \) \
                       -type f | sort)
if [ "${1:-}" = "--fix" ]; then
  clang-format -i "${files[@]}"
  echo "check-format: formatted ${#files[@]} files"
  exit 0
fi
if ! clang-format --dry-run -Werror "${files[@]}"; then
  echo "check-format: the files above are not formatted; run: bash deploy/check-format.sh --fix" >&2
  exit 1
fi
echo "check-format: ${#files[@]} files formatted ($(clang-format --version))"
