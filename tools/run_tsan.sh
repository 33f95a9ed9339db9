#!/usr/bin/env bash
# Builds the threaded tests with ThreadSanitizer (LFSRECON_SANITIZE=thread) in build-tsan/ and runs
# them with TBB's worker threads: determinism (thread counts, concurrent reconstructions,
# cancellation), knn, lfs, the mesh pipeline, and the CLI's batch mode (test_cli_batch runs the
# TSan-built `lfsrecon`, several inputs at once on one TBB pool; a report in the child exits it
# with 66 and fails the test: with the priorities race put back, 3 of 3 runs failed). A data race
# fails the run (halt_on_error: exit code 66); so does a failing test.
#
# Why an instrumented libtbb: Debian's libtbb is not built with -fsanitize=thread, so TSan cannot
# see the happens-before edges of task spawn and join inside it and reports every task boundary as
# a race (the first report was a lambda capture read by a worker in fair_split_tree.cpp's visit(),
# "previous write by main thread", the spawn being in libtbb). This stage used to run TBB with one
# thread instead, where TSan never sees two TBB tasks at once: it missed the use-after-free of the
# priorities in reconstruct.cpp (a task_group task still reading them while the caller freed them;
# fixed in 29d16f7), which ASan caught only by chance. Now tools/build_tsan_tbb.sh builds libtbb
# with -fsanitize=thread from Debian's own source package of the installed version (apt-get
# source onetbb; cached in BUILD_DIR/tbb-src and BUILD_DIR/tbb-install), the tests are built
# against it (TBB_DIR; CMake's build RPATH names its lib directory, and ldd checks that every test
# loads it) and run with TBB's default worker threads (one worker beside the calling thread on two
# cores; more in the tests' own concurrent std::threads). Measured with the old order reinstated
# (release(priorities) before side.wait()): test_determinism fails with "ThreadSanitizer: data
# race", write in release(priorities) (reconstruct.cpp) by the caller, previous read in the
# insertion order's side.run lambda (std::span of priorities) by a TBB worker, and a race of the
# vector's operator delete with the worker's reads (ConcurrentReconstructionsMatchSequential);
# the one-thread mode passed the same binary. It depends on the schedule (the worker must still be
# in the task, unsynchronised, when the caller frees): caught in 2 of 2 runs of test_determinism,
# in 2 of 5 runs of its CancelAt tests alone. No suppressions are needed (tests/tsan.supp).
#
# Fallback: if the instrumented libtbb cannot be built (no network for apt-get source, no root),
# the run says so loudly and falls back to the old mode: a preloaded shim holds
# tbb::global_control(max_allowed_parallelism, 1) for the whole process, so there are no TBB
# worker threads and TSan checks only concurrent reconstructions from several std::threads and the
# library's own synchronisation. LFSRECON_TSAN_ONE_THREAD=1 forces that mode.
#
# Usage: bash tools/run_tsan.sh [BUILD_DIR] [-- extra gtest arguments]
#   JOBS=N                      parallel compile jobs (default 2)
#   LFSRECON_TSAN_ONE_THREAD=1  the one-thread fallback even when the instrumented libtbb builds
# Needs libtsan (part of Debian's gcc-12); for the instrumented libtbb also dpkg-dev (a dependency
# of build-essential), root or sudo and the Debian archive once (see tools/build_tsan_tbb.sh).
# Measured on the 2-core development machine (shared, so a range): libtbb 33-53 s (once; then
# cached), our tests 160-300 s of build, 140-320 s of tests (test_determinism, the longest, beside
# the three others; about 160 s in the one-thread mode): 6-10 minutes in all (341-582 s; 545 s
# from an empty build dir, libtbb included). test_cli_batch and the CLI add about 22 s of tests and a
# minute of build (measured: 283 s in all with libtbb cached).
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build="$root/build-tsan"
if [[ $# -gt 0 && $1 != "--" ]]; then build=$1; shift; fi
[[ ${1:-} == "--" ]] && shift
jobs=${JOBS:-2}
tests=(test_determinism test_knn test_lfs test_mesh_pipeline test_cli_batch)

start=$(date +%s)
run_env=()
tbb_prefix="$build/tbb-install"
tbb_mode=workers
if [[ ${LFSRECON_TSAN_ONE_THREAD:-0} == 1 ]]; then
  tbb_mode=one-thread
  echo "run_tsan: LFSRECON_TSAN_ONE_THREAD=1: TBB limited to one thread, races between TBB tasks not checked"
elif ! JOBS=$jobs bash "$root/tools/build_tsan_tbb.sh" "$tbb_prefix"; then
  tbb_mode=one-thread
  cat >&2 <<'WARN'
run_tsan: ##########################################################################################
run_tsan: WARNING: the TSan-instrumented libtbb could not be built (see above). FALLING BACK to the
run_tsan: one-thread shim: TBB runs NO worker threads, so races between TBB tasks are NOT checked.
run_tsan: ##########################################################################################
WARN
fi
if [[ $tbb_mode == workers ]]; then
  tbb_cmake=(-DTBB_DIR="$tbb_prefix/lib/cmake/TBB")
else
  # Debian's libtbb, also when this build dir was configured with the instrumented one before.
  tbb_cmake=(-UTBB_DIR)
fi

# RelWithDebInfo: optimised (TSan's slowdown is large at -O0), with line numbers in the reports.
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DLFSRECON_SANITIZE=thread \
  -DLFSRECON_BUILD_TESTS=ON -DLFSRECON_BUILD_BENCH=OFF -DLFSRECON_BUILD_TOOLS=ON "${tbb_cmake[@]}" >/dev/null
ninja -C "$build" -j "$jobs" "${tests[@]}" lfsrecon_cli

if [[ $tbb_mode == workers ]]; then
  # Every test must load the instrumented libtbb: with Debian's, every task boundary is a false race.
  want=$(readlink -f "$tbb_prefix/lib/libtbb.so.12")
  for t in "${tests[@]}" ../bin/lfsrecon; do
    got=$(ldd "$build/tests/$t" | awk '$1 == "libtbb.so.12" { print $3 }')
    if [[ -z $got || $(readlink -f "$got") != "$want" ]]; then
      echo "run_tsan: $t loads libtbb.so.12 from '${got:-nowhere}', not the instrumented $want" >&2
      exit 1
    fi
  done
  echo "run_tsan: the tests load the instrumented $want; TBB runs its worker threads"
else
  shim_src="$build/tsan_one_tbb_thread.cpp"
  shim="$build/libtsan_one_tbb_thread.so"
  cat >"$shim_src" <<'EOF'
// Preloaded by tools/run_tsan.sh in its one-thread fallback: no TBB worker threads for the whole
// process (see there).
#include <tbb/global_control.h>
namespace {
tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
}
EOF
  [[ -f $shim && $shim -nt $shim_src ]] || g++ -std=c++20 -O1 -shared -fPIC "$shim_src" -o "$shim" -ltbb
  # libtsan must come first in the preload list, before any uninstrumented library.
  run_env=("LD_PRELOAD=$(g++ -print-file-name=libtsan.so.2) $shim")
fi
echo "run_tsan: build took $(($(date +%s) - start)) s (TBB: $tbb_mode)"

# history_size=7: the "previous access" of a race by another thread is usually seconds old (a task
# that ran long before the free); with the default history its stack is "[failed to restore the
# stack]".
export TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1 history_size=7 suppressions=$root/tests/tsan.supp ${TSAN_OPTIONS:-}"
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
    grep -E "^(WARNING: ThreadSanitizer|SUMMARY: ThreadSanitizer|\[  FAILED  \])" "$logdir/$t.log" | head -20 || true
  fi
  return $rc
}

# Run the longest test beside the three others, two executables at a time on the 2-core machine.
status=0
run_one test_determinism "$@" &
pid=$!
for t in test_knn test_lfs test_mesh_pipeline test_cli_batch; do run_one "$t" "$@" || status=1; done
wait $pid || status=1
echo "run_tsan: total $(($(date +%s) - start)) s"
exit $status
