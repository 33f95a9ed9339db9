#!/usr/bin/env bash
# The main job on a built-in default input: set-up, build, then sample a hemisphere (a surface with
# one boundary loop, 20k blue-noise points), reconstruct it, and evaluate the mesh against the
# analytic surface. Outputs go to out/demo/. Usage: tools/demo.sh [BUILD_DIR]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$root/build}"
bash "$root/tools/build.sh" "$build" -DLFSRECON_BUILD_TOOLS=ON
bin="$build/bin/lfsrecon"
out="$root/out/demo"
mkdir -p "$out"
"$bin" sample --shape hemisphere --n 20000 --sampling blue --seed 1 --no-sampling-radius \
  -o "$out/hemisphere.ply" --truth "$out/hemisphere.truth.json"
"$bin" reconstruct "$out/hemisphere.ply" -o "$out/hemisphere.mesh.ply" --report "$out/reconstruct.report.json"
"$bin" eval "$out/hemisphere.mesh.ply" --points "$out/hemisphere.ply" --truth "$out/hemisphere.truth.json"
echo "demo: outputs in $out (binary: $bin; per-stage times in $out/reconstruct.report.json)"
