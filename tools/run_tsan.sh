#!/usr/bin/env bash
# Builds the threaded tests with ThreadSanitizer (LFSRECON_SANITIZE=thread) in build-tsan/ and runs
# them: determinism (thread counts, concurrent reconstructions, cancellation), knn, lfs and the
# mesh pipeline. A data race fails the run (halt_on_error: exit code 66); so does a failing test.
#
# Why TBB runs with one thread here: Debian's libtbb is not built with -fsanitize=thread, so TSan
# cannot see the happens-before edges of task spawn and join inside it and reports every task
# boundary as a race (measured: the first report is a lambda capture read by a worker in
# fair_split_tree.cpp's visit(), "previous write by main thread", the spawn being in libtbb).
# By default a preloaded shim holds tbb::global_control(max_allowed_parallelism, 1) for the whole
# process: no TBB worker threads, and TSan checks what it can judge - concurrent reconstructions
# from several std::threads (shared state, statics, caches, cancellation) and all of the library's
# own synchronisation. With a TSan-instrumented libtbb on LD_LIBRARY_PATH, set
# LFSRECON_TSAN_TBB_WORKERS=1 to run with TBB's workers (tests/tsan.supp then filters what remains
# of TBB's header-side bookkeeping).
#
# Usage: bash tools/run_tsan.sh [BUILD_DIR] [-- extra gtest arguments]
#   JOBS=N                      parallel compile jobs (default 2)
#   LFSRECON_TSAN_TBB_WORKERS=1 do not preload the one-thread shim (see above)
# Needs libtsan (part of Debian's gcc-12). About 3 minutes of build and 3-4 of tests on the
# 2-core development machine when it is otherwise idle.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build="$root/build-tsan"
if [[ $# -gt 0 && $1 != "--" ]]; then build=$1; shift; fi
[[ ${1:-} == "--" ]] && shift
jobs=${JOBS:-2}
tests=(test_determinism test_knn test_lfs test_mesh_pipeline)

start=$(date +%s)
# RelWithDebInfo: optimised (TSan's slowdown is large at -O0), with line numbers in the reports.
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DLFSRECON_SANITIZE=thread \
  -DLFSRECON_BUILD_TESTS=ON -DLFSRECON_BUILD_BENCH=OFF -DLFSRECON_BUILD_TOOLS=OFF >/dev/null
ninja -C "$build" -j "$jobs" "${tests[@]}"

run_env=()
if [[ ${LFSRECON_TSAN_TBB_WORKERS:-0} != 1 ]]; then
  shim_src="$build/tsan_one_tbb_thread.cpp"
  shim="$build/libtsan_one_tbb_thread.so"
  cat >"$shim_src" <<'EOF'
// Preloaded by tools/run_tsan.sh: no TBB worker threads for the whole process (see there).
#include <tbb/global_control.h>
namespace {
tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
}
EOF
  [[ -f $shim && $shim -nt $shim_src ]] || g++ -std=c++20 -O1 -shared -fPIC "$shim_src" -o "$shim" -ltbb
  # libtsan must come first in the preload list, before any uninstrumented library.
  run_env=("LD_PRELOAD=$(g++ -print-file-name=libtsan.so.2) $shim")
fi
echo "run_tsan: build took $(($(date +%s) - start)) s${run_env:+ (TBB limited to one thread)}"

export TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1 suppressions=$root/tests/tsan.supp ${TSAN_OPTIONS:-}"
# Some kernels randomise mmap with more bits than GCC 12's TSan accepts ("unexpected memory
# mapping"); running without address-space randomisation avoids that.
launcher=()
if command -v setarch >/dev/null 2>&1 && setarch "$(uname -m)" -R true 2>/dev/null; then
  launcher=(setarch "$(uname -m)" -R)
fi

logdir="$build/tsan-logs"
mkdir -p "$logdir"
run_one() {
  local t=$1 t0 rc=0
  t0=$(date +%s)
  env "${run_env[@]}" "${launcher[@]}" "$build/tests/$t" --gtest_brief=1 "${@:2}" \
    >"$logdir/$t.log" 2>&1 || rc=$?
  if [[ $rc == 0 ]]; then
    echo "run_tsan: $t passed ($(($(date +%s) - t0)) s)"
  else
    echo "run_tsan: $t FAILED with exit code $rc ($(($(date +%s) - t0)) s); log: $logdir/$t.log"
    grep -E "^(SUMMARY: ThreadSanitizer|\[  FAILED  \])" "$logdir/$t.log" | head -20 || true
  fi
  return $rc
}

# With TBB on one thread each executable keeps about one core busy: run the longest test beside
# the three others, two at a time on the 2-core machine.
status=0
run_one test_determinism "$@" &
pid=$!
for t in test_knn test_lfs test_mesh_pipeline; do run_one "$t" "$@" || status=1; done
wait $pid || status=1
echo "run_tsan: total $(($(date +%s) - start)) s"
exit $status
