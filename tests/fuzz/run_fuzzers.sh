#!/usr/bin/env bash
# Builds the libFuzzer targets of the io readers with clang (ASan + UBSan) and runs each for the given
# number of seconds (default 20). Exits non-zero on the first finding; the crashing input is left in
# $BUILD/artifacts/. Usage: tests/fuzz/run_fuzzers.sh [seconds]
# Environment: LFSRECON_FUZZ_BUILD_DIR (default <repo>/build-fuzz), CXX (default clang++).
set -euo pipefail
seconds="${1:-20}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
build="${LFSRECON_FUZZ_BUILD_DIR:-$root/build-fuzz}"
cxx="${CXX:-clang++}"
case "$cxx" in *clang*) ;; *) cxx=clang++ ;; esac

generator=()
command -v ninja >/dev/null 2>&1 && generator=(-G Ninja)
cmake -S "$here" -B "$build" "${generator[@]}" -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
cmake --build "$build" -j "$(nproc 2>/dev/null || echo 2)"

mkdir -p "$build/artifacts"
for fmt in ply xyz off obj; do
  dict="$here/text.dict"
  [ "$fmt" = ply ] && dict="$here/ply.dict"
  # New inputs go to a scratch corpus: the committed seeds stay as they are.
  scratch="$build/corpus-$fmt"
  mkdir -p "$scratch"
  echo "== fuzz_read_$fmt for ${seconds}s"
  "$build/fuzz_read_$fmt" "$scratch" "$here/corpus/$fmt" -dict="$dict" -max_total_time="$seconds" \
    -timeout=10 -rss_limit_mb=2048 -max_len=65536 -print_final_stats=1 \
    -artifact_prefix="$build/artifacts/$fmt-" 2>&1 | grep -E "^(#[0-9]+ +DONE|Done|stat::number_of_executed_units|==|SUMMARY|ERROR)" || true
  if ls "$build/artifacts/$fmt-"* >/dev/null 2>&1; then
    echo "fuzz_read_$fmt: finding(s) in $build/artifacts/" >&2
    exit 1
  fi
done
echo "all fuzzers ran ${seconds}s each without findings"
