#!/usr/bin/env bash
# The peers table (issue 6 §1): the same inputs through lfsrecon and the peers (CGAL 5.5 AFSR,
# PCL 1.13 GP3, Open3D 0.16 BPA, see bench/peers/), every mesh evaluated by `lfsrecon eval`, one
# table as Markdown and JSON. Rerunnable: samples and scans are cached, every mesh is recomputed.
#
# Usage: tools/peers_table.sh [--big] [--only-big] [--inputs a,b,..] [--tools a,b,..] [--out DIR]
#                             [--lfsrecon BIN] [--build DIR] [--no-build] [--timeout SECONDS]
#   --big         also the fixtures at 1e6 points (a peer can take more than 10 minutes there)
#   --only-big    only the 1e6 fixtures
#   --inputs      subset of: sphere torus hemisphere cylinder moebius bunny kitten (default: all)
#   --tools       subset of: lfsrecon cgal_afsr pcl_gp3 open3d_bpa (default: all)
#   --out         output folder (default: out/peers); table.md and table.json land there
#   --lfsrecon    the lfsrecon binary (default: build/bin/lfsrecon, else BUILD/bin/lfsrecon)
#   --build       build folder of the peers (default: build-peers)
#   --no-build    do not (re)build the peers
#   --table-only  only rebuild table.md / table.json from the runs already in OUT/runs
#   --resample    regenerate the cached fixture samples (out/peers/data) with the current lfsrecon
#   --timeout     per run, seconds (default 600); a run that exceeds it is killed and listed as timeout
# Needs: tools/setup.sh --peers (the Debian packages), python3, and for the scans either
# /tmp/cgal/data or apt access (`apt-get download libcgal-demo`).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="$root/out/peers"
build="$root/build-peers"
lfsrecon_bin=""
do_build=1
resample=0
table_only=0
sizes=(100000)
inputs="sphere,torus,hemisphere,cylinder,moebius,bunny,kitten"
tools="lfsrecon,cgal_afsr,pcl_gp3,open3d_bpa"
timeout_s=600
cgal_data="${CGAL_DATA_DIR:-/tmp/cgal}"

while [ $# -gt 0 ]; do
  case "$1" in
    --big) sizes=(100000 1000000) ;;
    --only-big) sizes=(1000000) ;;
    --inputs) inputs="$2"; shift ;;
    --tools) tools="$2"; shift ;;
    --out) out="$2"; shift ;;
    --lfsrecon) lfsrecon_bin="$2"; shift ;;
    --build) build="$2"; shift ;;
    --no-build) do_build=0 ;;
    --resample) resample=1 ;;
    --table-only) table_only=1 ;;
    --timeout) timeout_s="$2"; shift ;;
    -h|--help) sed -n '2,22p' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "peers_table.sh: unknown option $1" >&2; exit 2 ;;
  esac
  shift
done

say() { echo "peers_table: $*" >&2; }

# --- table (from out/peers/runs: the inputs.txt list and one INPUT.TOOL.json per run) -------------
make_table() {
python3 - "$out" "$tools" "$lfsrecon_bin" <<'PY'
import json, os, sys, time, subprocess
out, tools, lfs_bin = sys.argv[1], sys.argv[2].split(","), sys.argv[3]
rows = [l.rstrip("\n").split("|") for l in open(os.path.join(out, "runs", "inputs.txt")) if l.strip()]
names = {"lfsrecon": "lfsrecon", "cgal_afsr": "CGAL AFSR", "pcl_gp3": "PCL GP3", "open3d_bpa": "Open3D BPA"}

def seconds(tool, run):
    if run is None: return None
    if tool == "lfsrecon":  # I/O excluded, as for the peers
        return sum(s["seconds"] for s in run.get("stages", []) if s["name"] not in ("read", "write"))
    return run.get("wall_seconds")

run_files = [os.path.join(out, "runs", n) for n in os.listdir(os.path.join(out, "runs")) if n.endswith(".run.json")]
last_run = max((os.path.getmtime(p) for p in run_files), default=time.time())
table = {"generated": time.strftime("%Y-%m-%d %H:%M:%S %Z", time.localtime(last_run)), "lfsrecon": lfs_bin,
         "load_average": open("/proc/loadavg").read().split()[:3], "inputs": []}
for name, pts, evargs, loops in rows:
    entry = {"input": name, "points_file": pts, "truth_boundary_loops": None if loops == "-" else int(loops), "tools": []}
    for tool in tools:
        p = os.path.join(out, "runs", f"{name}.{tool}.json")
        if not os.path.exists(p): continue
        r = json.load(open(p))
        run, ev = r.get("run") or {}, r.get("eval") or {}
        e = {"tool": tool, "status": r["status"], "seconds": seconds(tool, run) if r["status"] == "ok" else None,
             "cpu_seconds": r.get("cpu_seconds"), "threads": run.get("threads"), "peak_rss_bytes": run.get("peak_rss_bytes"),
             "points": run.get("points"), "triangles": ev.get("faces"),
             "non_manifold_edges": ev.get("non_manifold_edges"), "non_manifold_vertices": ev.get("non_manifold_vertices"),
             "boundary_loops": ev.get("boundary_loops"), "components": ev.get("components"),
             "orientable": ev.get("orientable"), "points_used": ev.get("points_used"),
             "mesh_to_surface": ev.get("mesh_to_surface"), "surface_to_mesh": ev.get("surface_to_mesh"),
             "parameters": run.get("parameters") if tool != "lfsrecon" else {k: run.get(k) for k in ("k", "c", "hops")}}
        if tool != "lfsrecon": e["phases"] = run.get("phases")
        if r["status"] != "ok": e["stderr"] = r.get("stderr", "")[-400:]
        entry["tools"].append(e)
    peer_t = [e["seconds"] for e in entry["tools"] if e["tool"] != "lfsrecon" and e["seconds"]]
    lfs = [e for e in entry["tools"] if e["tool"] == "lfsrecon" and e["seconds"]]
    entry["fastest_peer_seconds"] = min(peer_t) if peer_t else None
    entry["lfsrecon_over_fastest_peer"] = (lfs[0]["seconds"] / min(peer_t)) if (lfs and peer_t) else None
    table["inputs"].append(entry)
json.dump(table, open(os.path.join(out, "table.json"), "w"), indent=1)

def f(v, fmt="{:.3g}"):
    return "–" if v is None else fmt.format(v)
def secs(v):
    return "–" if v is None else (f"{v:.0f}" if v >= 100 else f"{v:#.3g}")
def err(s):
    return "–" if not s else f"{s['mean']:.2g} / {s['max']:.2g}"
md = []
md.append(f"Generated {table['generated']} with `{os.path.relpath(lfs_bin, os.getcwd()) if lfs_bin.startswith('/') else lfs_bin}`; "
          f"load average when the table was written {' '.join(table['load_average'])}. Time: wall seconds without file I/O. "
          "CPU: user + system seconds of the whole process (I/O included; the machine may be shared). "
          "Errors: mean / max distance in units of the input's mean nearest-neighbour spacing "
          "(mesh → surface, surface → mesh). Loops: boundary loops found (truth). "
          "Ratio: lfsrecon time / fastest peer time (< 1: lfsrecon is faster).")
md.append("")
md.append("| input | tool | time s | cpu s | threads | peak MB | triangles | non-manifold e / v | loops (truth) | points used | err mesh→surf | err surf→mesh | ratio |")
md.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for entry in table["inputs"]:
    truth = entry["truth_boundary_loops"]
    for e in entry["tools"]:
        ratio = ""
        if e["tool"] == "lfsrecon" and entry["lfsrecon_over_fastest_peer"] is not None:
            q = entry['lfsrecon_over_fastest_peer']
            ratio = f"{q:.3f} ({1 / q:.1f}× faster)" if q < 1 else f"{q:.3f} ({q:.1f}× slower)"
        if e["status"] != "ok":
            md.append(f"| {entry['input']} | {names.get(e['tool'], e['tool'])} | {e['status']} | | | | | | | | | | {ratio} |")
            continue
        nm = "–" if e["non_manifold_edges"] is None else f"{e['non_manifold_edges']} / {e['non_manifold_vertices']}"
        loops = "–" if e["boundary_loops"] is None else f"{e['boundary_loops']} ({'–' if truth is None else truth})"
        used = "–" if e["points_used"] is None else f"{100 * e['points_used']:.2f} %"
        mb = None if e["peak_rss_bytes"] is None else e["peak_rss_bytes"] / 2**20
        md.append(f"| {entry['input']} | {names.get(e['tool'], e['tool'])} | {secs(e['seconds'])} | {secs(e['cpu_seconds'])} | {f(e['threads'], '{}')} | "
                  f"{f(mb, '{:.0f}')} | {f(e['triangles'], '{}')} | {nm} | {loops} | {used} | "
                  f"{err(e['mesh_to_surface'])} | {err(e['surface_to_mesh'])} | {ratio} |")
md.append("")
md.append("Peer parameters (s = mean distance from a point to its nearest other point, each peer computing it "
          "with its own kNN structure inside its timed section):")
md.append("- CGAL AFSR: radius_ratio_bound = 5, beta = 0.52 (the manual's scale-free defaults), no perimeter bound; sequential.")
md.append("- PCL GP3: NormalEstimationOMP with k = 20; mu = 2.5, search radius = 2·mu·s = 5 s, 100 neighbours max, "
          "max surface angle 45°, triangle angles 10°–120°, normal consistency off; normals on all cores, GP3 sequential.")
md.append("- Open3D BPA: EstimateNormals(hybrid radius 4 s, max_nn 30) + OrientNormalsConsistentTangentPlane(16), "
          "radii {s, 2 s, 4 s}; kNN and normals on all cores, orientation and BPA sequential.")
lp = next((e["parameters"] for en in table["inputs"] for e in en["tools"] if e["tool"] == "lfsrecon" and e["parameters"]), {})
md.append(f"- lfsrecon: defaults (k = {lp.get('k')}, c = {lp.get('c')}, hops = {lp.get('hops')}); time = sum of its "
          "report's stages except read and write; its mesh keeps every input point as a vertex, so the unreferenced "
          "ones are dropped (bench/peers/peers_mesh_compact) before `lfsrecon eval`, as the peers do.")
md.append("- timeout: killed after the per-run limit (`--timeout`, default 600 s); error: see OUT/runs/INPUT.TOOL.stderr.")
open(os.path.join(out, "table.md"), "w").write("\n".join(md) + "\n")
print("\n".join(md))
PY
}


if [ "$table_only" -eq 1 ]; then
  [ -f "$out/runs/inputs.txt" ] || { say "no runs in $out/runs"; exit 1; }
  [ -n "$lfsrecon_bin" ] || lfsrecon_bin="$(cat "$out/runs/lfsrecon_bin.txt" 2>/dev/null || echo "$root/build/bin/lfsrecon")"
  make_table
  say "wrote $out/table.md and $out/table.json"
  exit 0
fi

# --- build the peers (heavy headers: one job, niced) ----------------------------------------------
if [ "$do_build" -eq 1 ]; then
  cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DLFSRECON_BUILD_TESTS=OFF >/dev/null
  # The list is read whole: `grep -q` would stop at the first match and, under pipefail, ninja's
  # SIGPIPE would turn a found target into "not found".
  targets="$(ninja -C "$build" -t targets all 2>/dev/null || true)"
  if ! grep -q '^peers:' <<<"$targets"; then
    say "no peer found by CMake: install them with 'bash tools/setup.sh --peers'"; exit 1
  fi
  nice -n 10 ninja -C "$build" -j1 peers >&2
fi
if [ -z "$lfsrecon_bin" ]; then
  if [ -x "$root/build/bin/lfsrecon" ]; then lfsrecon_bin="$root/build/bin/lfsrecon"
  else nice -n 10 ninja -C "$build" -j2 lfsrecon >&2; lfsrecon_bin="$build/bin/lfsrecon"; fi
fi
[ -x "$lfsrecon_bin" ] || { say "no lfsrecon binary at $lfsrecon_bin"; exit 1; }
compact="$build/bin/peers_mesh_compact"
[ -x "$compact" ] || { say "missing $compact (build the 'peers' target)"; exit 1; }

mkdir -p "$out/data" "$out/meshes" "$out/runs"
data="$out/data"

# Runs a command with a time limit and records its CPU seconds (user + sys of the whole process,
# I/O included): the machine is shared, so CPU time helps to read a wall time taken under load.
# Usage: timed CPUFILE STDOUTFILE STDERRFILE cmd...; exit status of cmd, 137 on timeout.
runner="$out/runs/.timed.py"
cat >"$runner" <<'PY'
import resource, subprocess, sys
cpu_file, out_file, err_file, limit = sys.argv[1:5]
cmd = sys.argv[5:]
with open(out_file, "w") as o, open(err_file, "a") as e:
    p = subprocess.Popen(cmd, stdout=o, stderr=e)
    try:
        rc = p.wait(timeout=float(limit))
    except subprocess.TimeoutExpired:
        p.kill(); p.wait(); rc = 137
u = resource.getrusage(resource.RUSAGE_CHILDREN)
open(cpu_file, "w").write(f"{u.ru_utime + u.ru_stime:.3f}\n")
sys.exit(rc if rc >= 0 else 128 - rc)
PY
timed() { python3 "$runner" "$1" "$2" "$3" "$timeout_s" "${@:4}"; }

# --- inputs ----------------------------------------------------------------------------------------
want() { case ",$1," in *",$2,"*) return 0 ;; *) return 1 ;; esac; }

fetch_scans() {
  if [ -f "$cgal_data/data/meshes/bunny00.off" ] && [ -f "$cgal_data/data/points_3/kitten.xyz" ]; then return 0; fi
  say "fetching the CGAL demo data (bunny, kitten) into $cgal_data"
  mkdir -p "$cgal_data"
  ( cd "$cgal_data"
    ls libcgal-demo_*.deb >/dev/null 2>&1 || apt-get download libcgal-demo >&2
    rm -rf x && dpkg-deb -x "$(ls libcgal-demo_*.deb | head -n1)" x
    tar -xzf x/usr/share/doc/libcgal-dev/data.tar.gz data/meshes/bunny00.off data/points_3/kitten.xyz )
}

# Each input: name|points file|eval reference args|truth loops (or "-")
input_rows=()
for n in "${sizes[@]}"; do
  tag=$([ "$n" -eq 1000000 ] && echo 1e6 || echo 1e5)
  for shape in sphere torus hemisphere cylinder moebius; do
    want "$inputs" "$shape" || continue
    p="$data/$shape-$tag.ply"; t="$data/$shape-$tag.truth.json"
    if [ "$resample" -eq 1 ] || [ ! -s "$p" ] || [ ! -s "$t" ]; then
      say "sampling $shape, n = $n"
      "$lfsrecon_bin" sample --shape "$shape" --n "$n" --sampling blue --truth "$t" -o "$p" --no-sampling-radius --quiet
    fi
    loops=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["boundary_loops"])' "$t")
    input_rows+=("$shape-$tag|$p|--truth $t|$loops")
  done
done
if [[ "${sizes[*]}" == *100000* ]] && { want "$inputs" bunny || want "$inputs" kitten; }; then
  fetch_scans
  if want "$inputs" bunny; then
    bunny="$cgal_data/data/meshes/bunny00.off"
    # The scan's own mesh is the reference; its boundary loops are the truth to compare with.
    loops=$("$lfsrecon_bin" eval "$bunny" --json --quiet | python3 -c 'import json,sys; print(json.load(sys.stdin)["boundary_loops"])')
    input_rows+=("bunny|$bunny|--reference $bunny|$loops")
  fi
  if want "$inputs" kitten; then
    input_rows+=("kitten|$cgal_data/data/points_3/kitten.xyz||-")
  fi
fi

# --- runs ------------------------------------------------------------------------------------------
# Every run leaves out/peers/runs/INPUT.TOOL.json = {"run": ..., "eval": ...} (or an error).
run_one() {  # input-name points-file eval-args tool
  local name="$1" pts="$2" evargs="$3" tool="$4"
  local mesh="$out/meshes/$name.$tool.ply" runj="$out/runs/$name.$tool.run.json"
  local res="$out/runs/$name.$tool.json" err="$out/runs/$name.$tool.stderr" status=ok
  local cpu="$out/runs/$name.$tool.cpu" rc=0
  rm -f "$mesh" "$runj" "$res" "$err" "$cpu"
  if [ "$tool" = lfsrecon ]; then
    local raw="$out/meshes/$name.lfsrecon.raw.ply"
    timed "$cpu" /dev/null "$err" "$lfsrecon_bin" reconstruct "$pts" -o "$raw" --report "$runj" --quiet || rc=$?
    if [ $rc -eq 0 ]; then
      # lfsrecon keeps every input point as a vertex; drop the unreferenced ones so that
      # points_used counts what the mesh really uses, as for the peers.
      "$compact" "$raw" "$mesh" >/dev/null 2>>"$err" || status=error
      rm -f "$raw"
    fi
  else
    timed "$cpu" "$runj" "$err" "$build/bin/peer_$tool" "$pts" -o "$mesh" || rc=$?
  fi
  if [ $rc -ne 0 ]; then status=$([ $rc -eq 137 ] && echo timeout || echo error); fi
  local evj="$out/runs/$name.$tool.eval.json"
  rm -f "$evj"
  if [ "$status" = ok ]; then
    # shellcheck disable=SC2086  # evargs is "--truth FILE" / "--reference FILE" / empty
    "$lfsrecon_bin" eval "$mesh" --points "$pts" $evargs --json --quiet >"$evj" 2>>"$err" || status=eval_error
  fi
  python3 - "$res" "$tool" "$status" "$runj" "$evj" "$err" "$cpu" <<'PY'
import json, sys
res, tool, status, runj, evj, err, cpu = sys.argv[1:]
def load(p):
    try:
        with open(p) as f: return json.load(f)
    except Exception: return None
out = {"tool": tool, "status": status, "run": load(runj), "eval": load(evj)}
try: out["cpu_seconds"] = float(open(cpu).read())
except Exception: out["cpu_seconds"] = None
if status != "ok":
    try: out["stderr"] = open(err).read()[-2000:]
    except Exception: pass
json.dump(out, open(res, "w"), indent=1)
PY
  say "$name $tool: $status"
}

say "lfsrecon: $lfsrecon_bin; peers: $build/bin; load: $(cut -d' ' -f1-3 /proc/loadavg)"
printf '%s\n' "${input_rows[@]}" >"$out/runs/inputs.txt"
echo "$lfsrecon_bin" >"$out/runs/lfsrecon_bin.txt"
IFS=',' read -r -a tool_list <<<"$tools"
for row in "${input_rows[@]}"; do
  IFS='|' read -r name pts evargs loops <<<"$row"
  for tool in "${tool_list[@]}"; do
    if [ "$tool" != lfsrecon ] && [ ! -x "$build/bin/peer_$tool" ]; then say "skip $tool (not built)"; continue; fi
    run_one "$name" "$pts" "$evargs" "$tool"
  done
done

make_table
say "wrote $out/table.md and $out/table.json"
