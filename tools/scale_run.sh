#!/usr/bin/env bash
# Scaling runs of `lfsrecon reconstruct` (issue 6: time per point at 10M within 1.25x of 1M, peak
# memory <= 300 bytes per input point). For every size N: a jittered-grid torus of exactly N points
# (`bench_memory --generate`, float xyz, ~1 s per 10M points), `lfsrecon reconstruct --threads T`
# under /usr/bin/time -v (wall time, peak RSS), the stage times and per-stage peaks of its JSON
# report, and the mesh's topology from `lfsrecon eval --json` (Euler characteristic, boundary
# loops, non-manifold elements; skipped with -E). Writes OUT/scale.md (table) and OUT/scale.json.
# Needs about 300 bytes x N of memory and 25 (input 12 + mesh 37) bytes x N of disk in OUT;
# refuses a size whose estimate exceeds MemAvailable. Manual use only: never run by CI or ctest.
#
# Usage: tools/scale_run.sh [-b BUILD_DIR] [-t THREADS] [-E] [-K] OUT_DIR N [N...]
#   -b  build folder holding bin/lfsrecon and bench/bench_memory (default: build)
#   -t  threads for the reconstruction (default 2)
#   -E  no `lfsrecon eval` (saves a minute and ~2x the mesh's size in memory at 30M)
#   -K  keep the generated inputs and the meshes (default: deleted after each size)
# Example: tools/scale_run.sh -b build /tmp/scale 1000000 10000000 30000000
set -euo pipefail

build=build threads=2 eval=1 keep=0
while getopts "b:t:EK" opt; do
  case $opt in
    b) build=$OPTARG ;;
    t) threads=$OPTARG ;;
    E) eval=0 ;;
    K) keep=1 ;;
    *) sed -n '2,20p' "$0" >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
if [ $# -lt 2 ]; then sed -n '2,20p' "$0" >&2; exit 2; fi
out=$1; shift
cli=$build/bin/lfsrecon gen=$build/bench/bench_memory
for exe in "$cli" "$gen"; do
  [ -x "$exe" ] || { echo "scale_run: $exe not found (build the lfsrecon_cli and bench_memory targets)" >&2; exit 1; }
done
[ -x /usr/bin/time ] || { echo "scale_run: /usr/bin/time (GNU time) is needed for the peak RSS" >&2; exit 1; }
mkdir -p "$out"

for n in "$@"; do
  avail_kb=$(awk '/MemAvailable/ {print $2}' /proc/meminfo)
  need_kb=$((n * 300 / 1024 + 65536))
  if [ "$need_kb" -gt "$avail_kb" ]; then
    echo "scale_run: N = $n needs about $((need_kb / 1024)) MiB, only $((avail_kb / 1024)) MiB available: skipped" >&2
    echo "{\"points\": $n, \"skipped\": \"needs about $((need_kb / 1024)) MiB, $((avail_kb / 1024)) MiB available\"}" > "$out/run_$n.json"
    continue
  fi
  in=$out/torus_$n.ply mesh=$out/mesh_$n.ply
  echo "scale_run: N = $n: generating" >&2
  "$gen" --generate "$n" "$in"
  echo "scale_run: N = $n: reconstructing" >&2
  /usr/bin/time -v "$cli" reconstruct "$in" -o "$mesh" --threads "$threads" --quiet --report "$out/report_$n.json" \
    2> "$out/time_$n.txt"
  if [ "$eval" = 1 ]; then
    echo "scale_run: N = $n: evaluating" >&2
    "$cli" eval "$mesh" --json --quiet > "$out/eval_$n.json"
  fi
  python3 - "$n" "$out" "$threads" <<'EOF'
import json, re, sys
n, out, threads = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
t = open(f"{out}/time_{n}.txt").read()
def field(name):
    m = re.search(re.escape(name) + r":\s*(.+)", t)
    return m.group(1).strip() if m else None
wall = field("Elapsed (wall clock) time (h:mm:ss or m:ss)")
secs = 0.0
for part in wall.split(":"):
    secs = secs * 60 + float(part)
rss = int(field("Maximum resident set size (kbytes)")) * 1024
rep = json.load(open(f"{out}/report_{n}.json"))
d = rep["diagnostics"]
run = {"points": n, "threads": threads, "wall_seconds": secs, "us_per_point": 1e6 * secs / n,
       "peak_rss_bytes": rss, "peak_bytes_per_point": rss / n,
       "report_peak_rss_bytes": rep.get("peak_rss_bytes"),
       "stages": {s["name"]: {"seconds": s["seconds"], "peak_rss_bytes": s.get("peak_rss_bytes")} for s in rep["stages"]},
       "triangles": rep["triangles"], "boundary_loops": rep["boundary_loops"], "orientable": rep["orientable"],
       "unused_points": d["unused_points"], "excluded_points": d["excluded_points"], "hops_used": d["hops_used"]}
try:
    e = json.load(open(f"{out}/eval_{n}.json"))
    topo = e.get("topology", e)
    for key in ("euler_characteristic", "components", "non_manifold_edges", "non_manifold_vertices", "boundary_loops"):
        if key in topo:
            run["eval_" + key] = topo[key]
except (OSError, ValueError):
    pass
json.dump(run, open(f"{out}/run_{n}.json", "w"), indent=1)
EOF
  if [ "$keep" = 0 ]; then rm -f "$in" "$mesh"; fi
done

python3 - "$out" "$@" <<'EOF'
import json, sys
out, sizes = sys.argv[1], [int(s) for s in sys.argv[2:]]
runs = [json.load(open(f"{out}/run_{n}.json")) for n in sizes]
json.dump(runs, open(f"{out}/scale.json", "w"), indent=1)
done = [r for r in runs if "skipped" not in r]
base = done[0]["us_per_point"] if done else None
stages = ["read", "knn", "lfs", "graph", "subsample", "voronoi", "adjacency", "faces", "reinsert", "write"]
lines = ["| points | wall s | us/point | vs first | peak RSS MB | B/point | " + " | ".join(stages) +
         " | triangles | chi | loops | unused | non-manifold e/v |",
         "|" + "---|" * (11 + len(stages))]
for r in runs:
    if "skipped" in r:
        lines.append(f"| {r['points']} | skipped: {r['skipped']} |")
        continue
    st = " | ".join(f"{r['stages'].get(s, {}).get('seconds', 0):.2f}" for s in stages)
    lines.append(f"| {r['points']} | {r['wall_seconds']:.1f} | {r['us_per_point']:.2f} | {r['us_per_point'] / base:.2f} | "
                 f"{r['peak_rss_bytes'] / 1e6:.0f} | {r['peak_bytes_per_point']:.0f} | {st} | {r['triangles']} | "
                 f"{r.get('eval_euler_characteristic', '-')} | {r['boundary_loops']} | {r['unused_points']} | "
                 f"{r.get('eval_non_manifold_edges', '-')}/{r.get('eval_non_manifold_vertices', '-')} |")
open(f"{out}/scale.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
EOF
