#!/usr/bin/env bash
# Set-up, build and the whole test suite (Release). Usage: tools/run_tests.sh [BUILD_DIR]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$root/build}"
bash "$root/tools/build.sh" "$build" -DLFSRECON_BUILD_TESTS=ON -DLFSRECON_BUILD_TOOLS=ON
# The real scans tests/test_scans.cpp reads (Debian's libcgal-demo data; LFSRECON_SCAN_DATA=skip to skip).
bash "$root/tools/fetch_scan_data.sh" || echo "run_tests.sh: warning: the scans were not fetched; tests/test_scans will say how to get them" >&2
ctest --test-dir "$build" --output-on-failure -j "$(nproc)"
