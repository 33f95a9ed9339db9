#!/usr/bin/env bash
# Builds libtbb with -fsanitize=thread from Debian's own source package of the installed oneTBB
# (source package onetbb, the version of the installed libtbb-dev) and installs it into
# PREFIX (default build-tsan/tbb-install), for tools/run_tsan.sh.
#
# Why: Debian's libtbb is not instrumented, so TSan cannot see the happens-before edges of task
# spawn, steal and join inside it: with real worker threads every task boundary looks like a race,
# and without workers (the old one-thread mode) TSan never sees two TBB tasks run at once - it
# missed the priorities use-after-free in reconstruct.cpp (fixed in 29d16f7). With an instrumented
# libtbb the scheduler's own atomics and futexes carry those edges.
#
# What: apt-get source (a deb-src entry for the same URIs and suites as
# /etc/apt/sources.list.d/debian.sources is added once, as debian-src.sources, if no deb-src entry
# exists), then only the tbb library: no tests, no tbbmalloc, no tbbbind, no python.
# TBB_SANITIZE=thread is oneTBB's own option (cmake/sanitize.cmake; it also turns IPO off, under
# which GCC would not instrument). Debian's patches are applied by apt-get source; Debian's build
# flags are not used (hardening does not matter for a test library). Cached: nothing is done when
# PREFIX holds an install made from the same version by this script.
# Nothing is downloaded from anywhere but the Debian archive configured for apt.
#
# Usage: bash tools/build_tsan_tbb.sh [PREFIX]     JOBS=N compile jobs (default 2)
# Needs root or sudo for the sources file and apt-get update (only when the source is not yet
# fetched), dpkg-dev (apt-get source; a dependency of build-essential, so tools/setup.sh has it),
# network access to the Debian archive, cmake, ninja, g++. Measured on the 2-core machine:
# fetch 2 s, build 53 s (30 objects, RelWithDebInfo).
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
prefix=${1:-$root/build-tsan/tbb-install}
work=$(dirname "$prefix")/tbb-src
jobs=${JOBS:-2}

version=$(dpkg-query -W -f='${source:Version}' libtbb-dev 2>/dev/null || true)
srcpkg=$(dpkg-query -W -f='${source:Package}' libtbb-dev 2>/dev/null || true)
if [[ -z $version || -z $srcpkg ]]; then
  echo "build_tsan_tbb: libtbb-dev is not installed (tools/setup.sh)" >&2
  exit 1
fi
stamp="$prefix/.lfsrecon-tsan-tbb"
if [[ -f $stamp && $(cat "$stamp") == "$srcpkg $version" ]]; then
  echo "build_tsan_tbb: $srcpkg $version with -fsanitize=thread already in $prefix"
  exit 0
fi
start=$(date +%s)

SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
upstream=${version#*:}
upstream=${upstream%-*}
srcdir="$work/$srcpkg-$upstream"
if [[ ! -f $srcdir/.lfsrecon-fetched ]]; then
  command -v dpkg-source >/dev/null || {
    echo "build_tsan_tbb: apt-get source needs dpkg-dev (build-essential, tools/setup.sh)" >&2; exit 1; }
  # The configured sources only have 'Types: deb'. Add the matching deb-src entries once, in a
  # separate file, unless some deb-src entry already exists.
  if ! grep -rqs -E '^(Types:.*deb-src|deb-src )' /etc/apt/sources.list /etc/apt/sources.list.d/; then
    main_sources=/etc/apt/sources.list.d/debian.sources
    [[ -f $main_sources ]] || {
      echo "build_tsan_tbb: no deb-src entry and no $main_sources to derive one from" >&2; exit 1; }
    echo "build_tsan_tbb: adding /etc/apt/sources.list.d/debian-src.sources (deb-src of $main_sources)"
    { echo "# Added by lfsrecon tools/build_tsan_tbb.sh: the deb-src twins of debian.sources."
      sed -e 's/^Types:.*/Types: deb-src/' "$main_sources"; } |
      $SUDO tee /etc/apt/sources.list.d/debian-src.sources >/dev/null
  fi
  $SUDO apt-get update -qq
  rm -rf "$work"
  mkdir -p "$work"
  # apt-get source verifies the .dsc against the archive's signed index and applies Debian's patches.
  (cd "$work" && apt-get source -qq "$srcpkg=$version" 2>&1 | grep -v '^W: Download is performed unsandboxed' || true)
  [[ -f $srcdir/CMakeLists.txt ]] || { echo "build_tsan_tbb: apt-get source $srcpkg=$version failed" >&2; exit 1; }
  touch "$srcdir/.lfsrecon-fetched"
fi
fetched=$(date +%s)

# RelWithDebInfo: optimised, with line numbers in TSan's stacks. TBB_STRICT=OFF: GCC 12's -Wtsan
# notes (atomic_thread_fence is not modelled by TSan) must not stop the build; TBB's only fence in
# the installed headers (_machine.h) is the same one our tests already compile.
cmake -S "$srcdir" -B "$work/build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DTBB_SANITIZE=thread -DTBB_TEST=OFF -DTBB_EXAMPLES=OFF -DTBBMALLOC_BUILD=OFF \
  -DTBBMALLOC_PROXY_BUILD=OFF -DTBB4PY_BUILD=OFF -DTBB_DISABLE_HWLOC_AUTOMATIC_SEARCH=ON \
  -DTBB_STRICT=OFF -DCMAKE_INSTALL_PREFIX="$prefix" -DCMAKE_INSTALL_LIBDIR=lib >/dev/null
# With the options above the default target is the tbb library alone (tbbbind needs hwloc, which
# is not searched for).
# GCC 12 warns (-Wtsan) at each inlined atomic_thread_fence, which TSan does not model: TBB uses
# one, in atomic_fence_seq_cst() (include/oneapi/tbb/detail/_machine.h), for its Dekker-style
# sleep/wake handshake in concurrent_monitor, whose data is otherwise guarded by a mutex - no
# report came from it. The hundreds of warning lines go to a log, shown only if the build fails.
if ! ninja -C "$work/build" -j "$jobs" >"$work/build.log" 2>&1; then
  tail -40 "$work/build.log" >&2
  echo "build_tsan_tbb: the build failed; log: $work/build.log" >&2
  exit 1
fi
rm -rf "$prefix"
cmake --install "$work/build" >/dev/null
[[ -f $prefix/lib/cmake/TBB/TBBConfig.cmake ]] || {
  echo "build_tsan_tbb: no TBBConfig.cmake in $prefix after install" >&2; exit 1; }
echo "$srcpkg $version" >"$stamp"
end=$(date +%s)
echo "build_tsan_tbb: $srcpkg $version built in $((end - fetched)) s (fetch $((fetched - start)) s) into $prefix"
