#!/usr/bin/env bash
# Runs every benchmark in bench/ (Python scripts and the compiled C++ ones) and prints their output.
set -uo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck disable=SC1091
source "$root/tools/env.sh"
rc=0
for b in "$root"/bench/bench_*.py; do
  echo "=== $(basename "$b")"
  python3 "$b" || rc=1
done
for b in "$root"/bench/bench_*.cpp; do
  [ -e "$b" ] || continue
  exe="$WS/devel/lib/hdif/$(basename "${b%.cpp}")"
  [ -x "$exe" ] || exe="$WS/build/hdif/$(basename "${b%.cpp}")"
  echo "=== $(basename "$exe")"
  "$exe" || rc=1
done
exit $rc
