#!/usr/bin/env bash
# The main job on a built-in default input: set-up, build, then sample a hemisphere (a surface with
# one boundary loop), compute its exact kNN and its boundary-aware lfs estimate, and print a summary.
# Outputs go to out/demo/. Usage: tools/demo.sh [BUILD_DIR]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$root/build}"
bash "$root/tools/build.sh" "$build" -DLFSRECON_BUILD_TOOLS=ON
bin="$build/bin/lfsrecon"
out="$root/out/demo"
mkdir -p "$out"
"$bin" sample --shape hemisphere --n 20000 --sampling blue --seed 1 -o "$out/hemisphere.ply" --truth "$out/hemisphere.truth.json"
"$bin" knn "$out/hemisphere.ply" -k 16 -o "$out/hemisphere.knn.bin" --report "$out/knn.report.json"
"$bin" lfs "$out/hemisphere.ply" -o "$out/hemisphere.lfs.ply" --report "$out/lfs.report.json"
echo "demo: outputs in $out (binary: $bin)"
