// Chains the stages of the reconstruction; see mesh/reconstruct.hpp.
// The finite input points are copied in spatial order first (ReconstructOptions::
// reorder_spatially), then clean_points removes duplicates and outliers (no stage sees any of
// them); `work_map` maps the working indices back to input indices at the end. Points whose φ is
// degenerate stay in the arrays but have no graph edges, hence no owner, and are skipped by
// reinsertion.
#include "lfsrecon/mesh/reconstruct.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <iterator>
#include <limits>
#include <map>
#include <span>
#include <utility>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/task_group.h>

#include "lfsrecon/clean/clean_points.hpp"
#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/spatial_order.hpp"
#include "lfsrecon/lfs/restricted_voronoi_cell.hpp"
#include "../core/in_range.hpp"
#include "../core/working_scale.hpp"
#include "../reinsert/insertion_order.hpp"

namespace lfsrecon {
namespace {

// Rough share of the total time of each stage, so that progress moves smoothly.
struct StagePlan {
  const char* name;
  double weight;
};
// Shares of the time, measured (1e6-point torus, 2 threads, 2026-12-20, working copy in spatial
// order: knn 0.71 s, lfs 0.59, graph 0.22, subsample 0.13, voronoi 0.11, adjacency 0.12, faces
// 0.15, reinsert 1.18 of 3.2 s), so that a progress bar's time-left estimate is not off by the
// reinsertion's share.
constexpr StagePlan kStages[] = {{"knn", 0.22}, {"lfs", 0.18}, {"graph", 0.07}, {"subsample", 0.04},
                                 {"voronoi", 0.035}, {"adjacency", 0.035}, {"faces", 0.05}, {"reinsert", 0.37}};

class StageRunner {
 public:
  StageRunner(const ProgressCallback& progress, std::vector<StageTime>& times) : progress_(progress), times_(times) {}

  template <typename F>
  decltype(auto) run(std::size_t stage, F&& f) {
    report(kStages[stage].name, done_);
    struct Finish {
      StageRunner* self; std::size_t stage; std::chrono::steady_clock::time_point t0;
      ~Finish() { self->record(stage, t0, true); }
    } finish{this, stage, std::chrono::steady_clock::now()};
    return f();
  }

  // Work of `stage` done outside its run(): the insertion order, built by a side task beside the
  // adjacency and faces stages and waited for before the reinsertion. Its time counts as the
  // stage's, without progress, so that the stage times add up to the run for any thread count
  // (with one thread the task ran at the wait, outside every stage: 0.11-0.12 s of a 1e6 run).
  template <typename F>
  void add_time(std::size_t stage, F&& f) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    record(stage, t0, false);
  }

  void report(const char* name, double fraction) const {
    if (progress_ && !progress_(name, std::min(1.0, fraction))) throw Error(ErrorCode::cancelled, std::string("cancelled during ") + name);
  }

 private:
  // A stage run again (adaptive hops) adds to its time, and to the progress only once.
  void record(std::size_t stage, std::chrono::steady_clock::time_point t0, bool progress) {
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (progress && !progressed_[stage]) {
      progressed_[stage] = true;
      done_ += kStages[stage].weight;
    }
    for (StageTime& st : times_)
      if (st.name == kStages[stage].name) {
        st.seconds += dt;
        return;
      }
    times_.push_back({kStages[stage].name, dt});
  }

  const ProgressCallback& progress_;
  std::vector<StageTime>& times_;
  double done_ = 0;
  bool progressed_[std::size(kStages)] = {};
};

// Triangle sides (u, v) of `triangles` (3 indices each) longer than c max(φ(u), φ(v)): no
// neighbourhood-graph edge under the paper's rule (a NaN φ counts as 0, as in the graph); and
// those longer than three times that. An edge in two triangles counts twice. O(t) for t
// triangles, parallel; reads the points and φ only (a binary search in the graph's rows instead
// added 0.3-0.4 s to a loaded 1e6-point run, this ~0.1).
struct LongSides {
  std::size_t long_sides = 0, very_long = 0;
};
LongSides long_sides(const PointView& points, std::span<const double> phi, double c, std::span<const index_t> triangles) {
  return tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, triangles.size() / 3, 4096), LongSides{},
      [&](const tbb::blocked_range<std::size_t>& r, LongSides count) {
        for (std::size_t t = r.begin(); t != r.end(); ++t)
          for (std::size_t k = 0; k < 3; ++k) {
            const index_t u = triangles[3 * t + k], v = triangles[3 * t + (k + 1) % 3];
            const double pu = std::isnan(phi[u]) ? 0.0 : phi[u], pv = std::isnan(phi[v]) ? 0.0 : phi[v];
            const double reach = c * std::max(pu, pv);
            const double len2 = (points.point(u) - points.point(v)).squaredNorm();
            count.long_sides += len2 > reach * reach ? 1 : 0;
            count.very_long += len2 > 9 * reach * reach ? 1 : 0;
          }
        return count;
      },
      [](LongSides a, const LongSides& b) {
        a.long_sides += b.long_sides;
        a.very_long += b.very_long;
        return a;
      });
}

// Topology checks on the final mesh (working indices) that no stage's own counters make: O(n + t +
// |E|): one union-find pass over the triangles (sequential), one scan of the graph's rows comparing
// two labels per edge (parallel), and the boundary loops' flags.
//  - split_components: the mesh separates what the neighbourhood graph connects. Mesh components
//    (through shared vertices) are grouped by the graph edges between them; a pair of components
//    counts as connected only with at least kMinCrossEdges graph edges between them, because a
//    single edge across a gap between two scanned pieces is noise, not a surface (measured: 1 such
//    edge on hippo1.ply, meshed as separate pieces). Measured where the mesh is wrong: 465 edges
//    between a bunny00 ear tip (120 vertices, 1e5-point uniform sample, 2 hops) split off as its own
//    closed component and the rest, 140 on triceratops (63 vertices), 430 on cube.pwn (999).
//    Tiny components are not ignored: a wrong split is often a small piece (the two above).
//  - unflagged_loops: boundary loops of the mesh on which fewer than a quarter of the vertices carry
//    the φ stage's boundary flag: a hole without boundary evidence (the faces stage's
//    interior_loops is the same idea on the site mesh, with half of the sites; the final loop runs
//    through every point, whose flags are sparser). Measured shares: 0.17 on the one hole of bull
//    (a closed surface), 0-0.15 on camel's 9 wrong loops; true boundaries of scans 0.41 (hippo2),
//    0.49 (hippo1) on the libcgal-demo scans.
struct MeshChecks {
  std::size_t unused = 0;  ///< points in no triangle
  std::size_t components = 0;
  std::size_t split_components = 0;
  std::size_t unflagged_loops = 0;
};
constexpr std::size_t kMinCrossEdges = 8;

// What a round's final mesh shows of being wrong, for choosing between rounds: `defects` is
// split_components + unflagged_loops, + 1 when more than 2% of the triangle sides are long (no
// graph edge: a site mesh too coarse for the surface, whose triangles cut through the solid).
// `very_long` counts the sides over 3 c max(φ): a few triangles spanning a thin part or a tight
// bend, too few for the share. They make a round refine (a finer round follows) but do not enter
// the choice between finished rounds: where 1 hop still has defects, counting them there made the
// choice fall on finer meshes with more holes and pieces (femur, lion-head, pig, spool of
// libcgal-demo: topology further from the source's). Very long sides per round (3 / 2 / 1 hops,
// adaptive off, 2026-12-21): 0 on the 9 fixture shapes' 20k blue-noise meshes, with or without
// 0.2-spacing noise (largest side 2.94 c max(φ)), and on 1e6-point blue-noise hemisphere and
// jittered torus; a flat ellipsoid (1, 0.3, 0.1; 1e5 points, rim lfs 2.2 spacings) 22 / 0 / 0,
// mesh -> surface 6.6 spacings at 3 hops and 0.17 at 2, where the 2% share never fired (88 long
// sides of 6e5); the vertices of libcgal-demo's bunny00 391 / 2 / 0. Against the rule without
// them, on the vertices of libcgal-demo's 139 meshes, 5 meshes change, none in topology: mesh ->
// source bunny00 1.77 -> 0.20 spacings, bear_bis 3.72 -> 0.14, refined_elephant 0.90 -> 0.18,
// mech-holes-shark 4.61 -> 1.31 (holes: the same); of the 31 scans 3 change (hippo2.ply 193 -> 4
// points unused and 3 -> 6 loops, poste_france.xyz 132 -> 50 and 1 -> 3, fin90 0 -> 2 unused).
// Measured share of long sides: <= 0.2% on the 27 fixture meshes (9 shapes, blue-noise, uniform
// and adaptive samples), 0.07-0.1% on the bunny and kitten; a 162-point icosphere 28% at 3 hops (9
// sites), 26% at 2, 0 at 1 (its exact triangulation).
struct RoundScore {
  std::size_t defects = 0;
  std::size_t very_long = 0;
  std::size_t unused = 0;  ///< working points in no triangle
};
RoundScore round_score(const ReconstructDiagnostics& d, const MeshChecks& checks, std::size_t triangle_sides) {
  const bool many_long = 50 * d.long_sides > triangle_sides;
  return {d.split_components + d.unflagged_loops + (many_long ? 1 : 0), d.very_long_sides, checks.unused};
}

MeshChecks check_mesh(const CsrGraph& graph, std::span<const index_t> triangles,
                      const std::vector<std::vector<index_t>>& loops, std::span<const std::uint8_t> is_boundary) {
  MeshChecks c;
  const std::size_t n = graph.vertex_count();
  if (n == 0 || triangles.empty()) {
    c.unused = n;
    return c;
  }
  std::vector<index_t> parent(n);
  for (std::size_t v = 0; v < n; ++v) parent[v] = static_cast<index_t>(v);
  auto find = [&](index_t v) {
    while (parent[v] != v) v = parent[v] = parent[parent[v]];  // path halving
    return v;
  };
  auto unite = [&](index_t a, index_t b) {
    a = find(a);
    b = find(b);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);
  };
  std::vector<std::uint8_t> used(n, 0);
  for (std::size_t t = 0; 3 * t < triangles.size(); ++t) {
    unite(triangles[3 * t], triangles[3 * t + 1]);
    unite(triangles[3 * t], triangles[3 * t + 2]);
    for (std::size_t k = 0; k < 3; ++k) used[triangles[3 * t + k]] = 1;
  }
  // label[v]: the root of v's mesh component. Graph edges between two components (both ends
  // vertices of the mesh: unused points are not part of what the mesh could have joined) are few
  // on any mesh; they are collected as label pairs and counted per pair.
  std::vector<index_t> label(n);
  for (std::size_t v = 0; v < n; ++v) label[v] = find(static_cast<index_t>(v));
  for (std::size_t v = 0; v < n; ++v) {
    c.components += used[v] && label[v] == v;
    c.unused += !used[v];
  }
  // The graph scan (12 entries per point) is most of the work: rows in fixed blocks in parallel,
  // each block's pairs in its own list, concatenated and sorted (the same pairs for any thread
  // count). Measured, 2e5-point torus: check_mesh was 1.3% of the pipeline's instructions, all
  // sequential, before this scan was split.
  using Pair = std::pair<index_t, index_t>;
  constexpr std::size_t kRowsPerBlock = 16384;
  std::vector<std::vector<Pair>> block_cross((n + kRowsPerBlock - 1) / kRowsPerBlock);
  tbb::parallel_for(std::size_t{0}, block_cross.size(), [&](std::size_t b) {
    for (std::size_t u = b * kRowsPerBlock, end = std::min(n, u + kRowsPerBlock); u < end; ++u)
      if (used[u])
        for (const index_t v : graph.neighbours_of(u))
          if (v > u && used[v] && label[u] != label[v])
            block_cross[b].emplace_back(std::min(label[u], label[v]), std::max(label[u], label[v]));
  });
  std::vector<Pair> cross;
  for (const auto& b : block_cross) cross.insert(cross.end(), b.begin(), b.end());
  std::sort(cross.begin(), cross.end());
  std::size_t groups = c.components;
  for (std::size_t i = 0, j = 0; i < cross.size(); i = j) {
    while (j < cross.size() && cross[j] == cross[i]) ++j;
    if (j - i < kMinCrossEdges) continue;
    const index_t a = find(cross[i].first), b = find(cross[i].second);
    if (a != b) {
      parent[std::max(a, b)] = std::min(a, b);
      --groups;
    }
  }
  c.split_components = c.components - groups;
  if (!is_boundary.empty())
    for (const auto& loop : loops) {
      std::size_t flagged = 0;
      for (const index_t v : loop) flagged += is_boundary[v] != 0;
      c.unflagged_loops += 4 * flagged < loop.size();
    }
  return c;
}

// Frees a vector's storage now (clear() keeps the capacity).
template <typename T>
void release(std::vector<T>& v) {
  std::vector<T>().swap(v);
}

}  // namespace

namespace {

// `owned`: the caller's array behind `input` (reconstruct(std::vector<double>&&)), freed as soon as
// the working copy exists; the output's vertices then come from that copy.
Reconstruction reconstruct_impl(const PointView& input, std::vector<double>* owned, const ReconstructOptions& options) {
  Reconstruction out;
  const std::size_t n_in = input.size();
  if (n_in > std::numeric_limits<index_t>::max() - 1)
    throw Error(ErrorCode::resource, "reconstruct: more points than 32-bit indices address");
  out.diagnostics.points = n_in;
  // Memory: every per-point array lives only from the stage that makes it to the last stage that
  // reads it (the kNN table, 12 bytes per neighbour, ends with the graph); the output arrays are
  // allocated at the end, when the stages' arrays are gone; index maps back to the input exist
  // only when points were removed. Measured peaks: reconstruct.hpp.
  // The working points: the finite ones, copied in spatial order (core/spatial_order.hpp) when
  // options.reorder_spatially, so that every stage's per-point arrays are read with locality
  // whatever the input's order; `kept[j]` is the input index of working point j (empty: identity).
  auto finite = [&](std::size_t i) {
    return std::isfinite(input.coord(i, 0)) && std::isfinite(input.coord(i, 1)) && std::isfinite(input.coord(i, 2));
  };
  std::vector<index_t> kept;
  std::vector<double> compact;
  PointView points = input;
  if (options.reorder_spatially) {
    kept = spatial_order(input);  // the non-finite points last
    while (!kept.empty() && !finite(kept.back())) {
      out.excluded.push_back(kept.back());
      kept.pop_back();
    }
  } else {
    std::size_t n_finite = 0;
    for (std::size_t i = 0; i < n_in; ++i) n_finite += finite(i) ? 1 : 0;
    if (n_finite != n_in) {
      kept.reserve(n_finite);
      out.excluded.reserve(n_in - n_finite);
      for (std::size_t i = 0; i < n_in; ++i) {
        if (finite(i))
          kept.push_back(static_cast<index_t>(i));
        else
          out.excluded.push_back(static_cast<index_t>(i));
      }
    }
  }
  if (!kept.empty() || n_in == 0 || !out.excluded.empty()) {
    compact.resize(3 * kept.size());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, kept.size(), 16384), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t j = r.begin(); j < r.end(); ++j)
        for (int d = 0; d < 3; ++d) compact[3 * j + static_cast<std::size_t>(d)] = input.coord(kept[j], d);
    });
    points = PointView(compact.data(), kept.size());
  }
  out.diagnostics.non_finite = out.excluded.size();
  // A handed-over input is freed now, before the kNN stage (the memory peak): the working copy
  // (`compact`, unscaled, kept to the end with `kept`) and the non-finite points set aside (`aside`,
  // 3 coordinates each, in the order of out.excluded) give the output's vertices back.
  const bool input_freed = owned != nullptr && points.data() != input.data();
  std::vector<double> aside;
  if (input_freed) {
    aside.reserve(3 * out.excluded.size());
    for (const index_t i : out.excluded)
      for (int d = 0; d < 3; ++d) aside.push_back(input.coord(i, d));
    release(*owned);
  }
  const std::size_t n = points.size();
  // Extreme scales (core/working_scale.hpp): the stages, whose φ predicates multiply several
  // squared distances, work on a copy scaled by a power of two, and φ is scaled back at the end.
  const int scale_exp = detail::working_scale_exponent(points);
  std::vector<double> scaled;
  if (scale_exp != 0) {
    scaled = detail::scaled_copy(points, scale_exp);
    points = PointView(scaled.data(), n);
    if (!input_freed) release(compact);
  }

  // The outputs over the input points: vertices = the input, φ NaN, normals and flags 0 where a
  // point takes no part; filled once nothing else is alive.
  auto fill_vertices = [&] {
    out.mesh.vertices.resize(3 * n_in);
    double* v = out.mesh.vertices.data();
    if (!input_freed) {
      for (std::size_t i = 0; i < n_in; ++i)
        for (int d = 0; d < 3; ++d) v[3 * i + static_cast<std::size_t>(d)] = input.coord(i, d);
      return;
    }
    for (std::size_t j = 0; j < kept.size(); ++j) std::copy_n(compact.data() + 3 * j, 3, v + 3 * std::size_t{kept[j]});
    for (std::size_t e = 0; e < out.diagnostics.non_finite; ++e) std::copy_n(aside.data() + 3 * e, 3, v + 3 * std::size_t{out.excluded[e]});
  };
  StageRunner runner(options.progress, out.stages);
  auto give_up = [&] {  // too few points for any surface: every input point excluded
    release(scaled);
    fill_vertices();
    if (owned != nullptr) release(*owned);
    release(kept);
    release(compact);
    out.phi.assign(n_in, std::numeric_limits<double>::quiet_NaN());
    out.normals.assign(3 * n_in, 0.0f);
    out.is_boundary.assign(n_in, 0);
    out.excluded.resize(n_in);
    for (std::size_t i = 0; i < n_in; ++i) out.excluded[i] = static_cast<index_t>(i);
    out.diagnostics.unused = n_in;
    out.warnings = result_warnings(out.diagnostics, n_in, out.mesh.triangle_count());
    runner.report("done", 1.0);
    return out;
  };
  if (n < 3) return give_up();

  KnnOptions knn_options = options.knn;
  knn_options.k = std::min<std::size_t>(knn_options.k, n - 1);
  // k >= n means "all the other points"; what the φ stage cannot take is named by its option.
  if (knn_options.k < 2 || knn_options.k > static_cast<std::size_t>(kMaxCellNeighbours))
    throw Error(ErrorCode::invalid_argument,
                "reconstruct: options.knn.k = " + std::to_string(options.knn.k) + " (" + std::to_string(knn_options.k) +
                    " after clamping to n - 1) is outside [2, " + std::to_string(kMaxCellNeighbours) +
                    "], the neighbours of each point's restricted Voronoi cell");
  // The cleaning is part of the "knn" stage: it is one kNN pass plus O(n k) scans on clean input
  // (a second pass only when it removed something), and the stage names are the CLI report's.
  // The stages get points in the working range (checked or scaled above), so they skip their own
  // check - but for a cleaned strict subset, whose robust extent may differ (see below).
  CleanResult clean = runner.run(0, [&] { return detail::clean_points_in_range(points, knn_options, options.clean); });
  out.diagnostics.duplicates = clean.duplicates;
  out.diagnostics.outliers = clean.outliers;
  out.diagnostics.clean = clean.diagnostics;
  auto input_of_kept = [&](std::size_t j) { return kept.empty() ? static_cast<index_t>(j) : kept[j]; };
  for (std::size_t j = 0; j < clean.role.size(); ++j)
    if (clean.role[j] != PointRole::kept) out.excluded.push_back(input_of_kept(j));
  // work_map[j]: input index of working point j (empty: identity - only without the spatial order
  // and with nothing removed). When the cleaning removed nothing it is `kept` itself: moved, or,
  // when `kept` must live on for the vertices of a handed-over input, viewed (4 B per point less).
  std::vector<index_t> work;
  std::span<const index_t> work_map;
  if (clean.kept.size() == clean.role.size() && !kept.empty()) {
    if (input_freed) {
      work_map = kept;
    } else {
      work = std::move(kept);
      work_map = work;
    }
  } else if (clean.kept.size() != n_in || !kept.empty()) {
    work.resize(clean.kept.size());
    for (std::size_t j = 0; j < work.size(); ++j) work[j] = input_of_kept(clean.kept[j]);
    work_map = work;
  }
  auto input_of = [&](std::size_t j) { return work_map.empty() ? static_cast<index_t>(j) : work_map[j]; };
  if (!input_freed) release(kept);
  release(clean.role);
  const std::size_t nw = clean.kept.size();
  release(clean.kept);
  // The working points: the input, `compact`, or the cleaning's copy (its size is nw either way).
  const std::vector<double> clean_xyz = std::move(clean.xyz);
  if (nw != points.size()) {
    points = PointView(clean_xyz.data(), nw);
    release(scaled);
    if (!input_freed) release(compact);
  }
  if (nw < 3) return give_up();
  KnnResult knn = std::move(clean.knn);
  const bool in_range = nw == n;  // nothing removed: the points checked above
  LfsResult lfs = runner.run(1, [&] {
    return in_range ? detail::estimate_lfs_in_range(points, knn, options.lfs) : estimate_lfs(points, knn, options.lfs);
  });
  out.diagnostics.lfs = lfs.diagnostics;
  release(lfs.front_distance);
  // The graph takes the rows only (the reach of a row is recomputed from the points, same bits).
  release(knn.dist2);
  // Degenerate points have NaN φ; the graph wants φ >= 0 everywhere and gives φ = 0 no edges of its
  // own (it may still be reached by a neighbour's ball, which is what makes sparse points usable).
  std::vector<double> graph_phi;
  if (std::any_of(lfs.phi.begin(), lfs.phi.end(), [](double p) { return !std::isfinite(p); })) {
    graph_phi = lfs.phi;
    for (double& p : graph_phi)
      if (!std::isfinite(p)) p = 0.0;
  }
  NeighbourhoodGraph graph = runner.run(2, [&] {
    const std::span<const double> phi = graph_phi.empty() ? std::span<const double>(lfs.phi) : std::span<const double>(graph_phi);
    return in_range ? detail::neighbourhood_graph_in_range(points, phi, &knn, options.graph)
                    : neighbourhood_graph(points, phi, &knn, options.graph);
  });
  out.diagnostics.graph = graph.diagnostics;
  knn = KnnResult{};
  release(graph_phi);

  std::vector<std::uint64_t> priorities = coordinate_priorities(points, options.seed);
  HopStableOptions hop_options;
  hop_options.seed = options.seed;
  hop_options.priorities = priorities;
  GraphVoronoiOptions voronoi_options;
  voronoi_options.priorities = priorities;
  // Steps 3-7; repeated with one hop less while the faces stage reports the sites too sparse for
  // the surface somewhere: open loops without boundary evidence, or sites no umbrella took (the
  // bunny's ears and the kitten's handle at 3 hops; never on the fixtures, where both are 0), or
  // while the final mesh has many sides that are no graph edge, separates what the graph connects
  // or has holes without boundary evidence (below, check_mesh). A repeat frees the previous
  // round's results before it builds new ones.
  SubsampleResult subsample;
  GraphVoronoi voronoi;
  SiteAdjacency adjacency;
  SiteMesh site_mesh;
  // The reinsertion's order reads the coordinates and the Voronoi regions only, so it is built by
  // a task beside the adjacency and faces stages (the faces stage is mostly sequential and leaves a
  // core idle); the stages themselves, and the progress reports, stay on the calling thread. A
  // repeated round waits for the task and builds the order again. (Measured, 1e6-point torus, 2
  // threads, 7 alternating runs each: adjacency + faces + reinsert median 2.11 -> 2.05 s, fastest
  // 2.03 -> 1.93 s; same mesh, same peak memory.)
  tbb::task_group side;
  detail::InsertionOrder order;
  struct WaitOnExit {  // a stage that throws must not leave the task running on our locals
    tbb::task_group& g;
    ~WaitOnExit() {
      try {
        g.wait();
      } catch (...) {  // the stage's own exception is the one that propagates
      }
    }
  } wait_on_exit{side};
  ReconstructedMesh mesh;
  RoundScore score;  // of the last round that ran to the end
  // One round of steps 3-7 at `hops`; returns false when it stopped after the faces stage because
  // that stage already found the sites too sparse (stop_when_sparse: a finer round follows).
  auto run_round = [&](unsigned hops, bool stop_when_sparse) {
    hop_options.hops = hops;
    out.diagnostics.hops_used = hops;
    subsample = SubsampleResult{};
    voronoi = GraphVoronoi{};
    adjacency = SiteAdjacency{};
    site_mesh = SiteMesh{};
    mesh = ReconstructedMesh{};
    if (priorities.empty()) {  // a repeat after a reinsertion, which runs without them (memory)
      priorities = coordinate_priorities(points, options.seed);
      hop_options.priorities = priorities;
      voronoi_options.priorities = priorities;
    }
    subsample = runner.run(3, [&] { return hop_stable_subsample(graph.graph, hop_options); });
    voronoi = runner.run(4, [&] { return graph_voronoi(graph.graph, subsample.sites, points, voronoi_options); });
    side.run([&] {  // the order's key is the seed-0 priorities: reused when they are those
      order = detail::insertion_order(points, voronoi.owner, voronoi.hop,
                                      options.seed == 0 ? std::span<const std::uint64_t>(priorities) : std::span<const std::uint64_t>{});
    });
    adjacency = runner.run(5, [&] { return site_adjacency(graph.graph, subsample.sites, voronoi.owner, options.adjacency); });
    site_mesh = runner.run(6, [&] { return site_faces(points, lfs.normals, adjacency, lfs.is_boundary, options.faces); });
    const SiteFacesDiagnostics& fd = site_mesh.diagnostics;
    if (stop_when_sparse && (fd.interior_loops > 0 || fd.sites_absorbed > 0)) {
      runner.add_time(7, [&] { side.wait(); });
      return false;
    }
    out.diagnostics.subsample = subsample.diagnostics;
    out.diagnostics.sites = subsample.sites.size();
    out.diagnostics.voronoi = voronoi.diagnostics;
    out.diagnostics.adjacency = adjacency.diagnostics;
    out.diagnostics.faces = site_mesh.diagnostics;
    out.diagnostics.site_triangles = site_mesh.triangles.size();
    // Reinsertion reads the graph, the Voronoi regions, the site mesh, normals and flags only; the
    // priorities (8 bytes per point at the pipeline's memory peak) are made again for a repeat.
    subsample = SubsampleResult{};
    adjacency = SiteAdjacency{};
    // The order's task may still be reading the priorities (seed 0): it is waited for before they
    // are freed. (Freeing first was a use-after-free found by ASan in CI, and when the task had not
    // started yet it silently built the order without them: a run-to-run difference in the mesh.)
    runner.add_time(7, [&] { side.wait(); });
    hop_options.priorities = {};
    voronoi_options.priorities = {};
    release(priorities);
    // The final mesh's checks are timed as part of the reinsertion, so that the stage times add
    // up to the run (they were outside every stage).
    MeshChecks checks;
    mesh = runner.run(7, [&] {
      ReconstructedMesh m =
          detail::reinsert_points_in_order(points, graph.graph, voronoi.owner, voronoi.hop, site_mesh, options.reinsert,
                                           lfs.normals, lfs.is_boundary, std::move(order), false);
      const LongSides sides = long_sides(points, lfs.phi, options.graph.c, m.mesh.triangles);
      out.diagnostics.long_sides = sides.long_sides;
      out.diagnostics.very_long_sides = sides.very_long;
      checks = check_mesh(graph.graph, m.mesh.triangles, m.boundary_loops, lfs.is_boundary);
      return m;
    });
    out.diagnostics.mesh_components = checks.components;
    out.diagnostics.split_components = checks.split_components;
    out.diagnostics.unflagged_loops = checks.unflagged_loops;
    score = round_score(out.diagnostics, checks, mesh.mesh.triangles.size());
    return true;
  };
  // Per hop count, the score of its round's final mesh (see round_score); absent: the round
  // stopped after the faces stage, or did not run.
  std::map<unsigned, RoundScore> scores;
  // Steps 3-7, from options.hops down while a round's mesh or site mesh shows the sites too sparse
  // for the surface somewhere:
  //  - the faces stage: open loops without boundary evidence, or sites no umbrella took (the bunny's
  //    ears and the kitten's handle at 3 hops; never on the fixtures, where both are 0); the round
  //    then stops before the reinsertion;
  //  - the final mesh (round_score): many sides that are no graph edge (a site mesh too coarse
  //    for the surface: a 162-point icosphere at 3 hops has 9 sites and cuts through the solid,
  //    exact at 1 hop), or any side three times the graph's reach (a thin part or tight bend),
  //    components the graph connects (the bunny00 sample's split-off ear tip at
  //    2 hops is whole at 1), holes without boundary flags.
  // A repeat frees the previous round's results before it builds new ones.
  unsigned hops = options.hops;
  for (;; --hops) {
    const bool may_refine = options.adaptive_hops && hops > 1;
    if (!run_round(hops, may_refine)) continue;
    scores[hops] = score;
    if (!may_refine || (score.defects == 0 && score.very_long == 0)) break;
  }
  // 1 hop is not always the best: on noisy scans, and where the sample is too sparse for a part of
  // the surface (parts 2-4 spacings thick), a finer subsample can mesh it worse. So when the last
  // round still has defects, the coarser rounds that stopped early are finished too, and a coarser
  // round replaces the finer one kept so far with at most half its defects and at most 0.5% of the
  // points more unused (the finer mesh is closer to the points, and nothing the user gave is to be
  // lost). At the default 3 hops that costs up to three more rounds (2 and 3 finished, the best one
  // again), only on inputs that get a warning anyway; no mesh is held beside another (memory).
  // Measured on the 59 of 184 libcgal-demo inputs (31 scans, the vertices of 139 meshes, 14
  // 1e5-point area-uniform samples of meshes) with defects at 3, 2 and 1 hops: 26 meshes change;
  // against the source meshes' topology (|d chi| + |d loops| + |d components|) 13 get closer, 3
  // further (parts of many-holed or many-part sources: bones, polygon_mesh, lion), summed 2097 ->
  // 1912; the noisy sphere scans sphere_20k(_normal).xyz 108 / 104 components and 83 / 77 loops
  // -> one component, 2 / 0 loops, blobby.xyz 27 -> 2 components; 256 more points unused in all.
  // Without the unused bound: 37 change, 3974 more points unused (boeing 78% -> 39% used).
  if (options.adaptive_hops && scores[hops].defects > 0 && hops < options.hops) {
    const std::size_t unused_slack = points.size() / 200;
    unsigned best = hops, last = hops;
    for (unsigned h = hops + 1; h <= options.hops; ++h) {
      if (!scores.contains(h)) {
        run_round(h, false);
        scores[h] = score;
        last = h;
      }
      const RoundScore &c = scores[h], &b = scores[best];
      if (2 * c.defects <= b.defects && c.unused <= b.unused + unused_slack) best = h;
      if (scores[best].defects == 0) break;
    }
    if (best != last) run_round(best, false);
  }
  out.diagnostics.reinsert = mesh.diagnostics;
  out.orientable = mesh.orientable;
  graph = NeighbourhoodGraph{};
  voronoi = GraphVoronoi{};
  site_mesh = SiteMesh{};

  // Map working indices back to input indices.
  if (work_map.empty()) {
    out.mesh.triangles = std::move(mesh.mesh.triangles);
  } else {
    out.mesh.triangles.resize(mesh.mesh.triangles.size());
    for (std::size_t t = 0; t < mesh.mesh.triangles.size(); ++t) out.mesh.triangles[t] = work_map[mesh.mesh.triangles[t]];
    release(mesh.mesh.triangles);
  }
  out.boundary_loops = std::move(mesh.boundary_loops);
  if (!work_map.empty())
    for (auto& loop : out.boundary_loops)
      for (index_t& v : loop) v = work_map[v];
  std::vector<std::uint8_t> used(n_in, 0);
  for (index_t v : out.mesh.triangles) used[v] = 1;
  if (work_map.empty()) {
    out.phi = std::move(lfs.phi);
    out.normals = std::move(lfs.normals);
    out.is_boundary = std::move(lfs.is_boundary);
  } else {
    out.phi.assign(n_in, std::numeric_limits<double>::quiet_NaN());
    out.normals.assign(3 * n_in, 0.0f);
    out.is_boundary.assign(n_in, 0);
    for (std::size_t j = 0; j < nw; ++j) {
      const index_t i = work_map[j];
      out.phi[i] = lfs.phi[j];
      for (std::size_t d = 0; d < 3; ++d) out.normals[3 * i + d] = lfs.normals[3 * j + d];
      out.is_boundary[i] = lfs.is_boundary[j];
    }
    release(lfs.phi);
    release(lfs.normals);
    release(lfs.is_boundary);
  }
  std::size_t used_count = 0;
  for (std::size_t j = 0; j < nw; ++j) {
    const index_t i = input_of(j);
    if (lfs.status[j] == CellStatus::degenerate) {
      ++out.diagnostics.degenerate;
      if (!used[i]) out.excluded.push_back(i);
    }
  }
  for (std::size_t i = 0; i < n_in; ++i) used_count += used[i];
  out.diagnostics.unused = n_in - used_count;
  release(used);
  release(lfs.status);
  release(work);
  fill_vertices();
  if (owned != nullptr) release(*owned);  // read in place to the end (no working copy was made)
  std::sort(out.excluded.begin(), out.excluded.end());
  if (scale_exp != 0)
    for (double& p : out.phi) p = std::ldexp(p, scale_exp);
  out.warnings = result_warnings(out.diagnostics, n_in, out.mesh.triangle_count());
  runner.report("done", 1.0);
  return out;
}

}  // namespace

Reconstruction reconstruct(const PointView& points, const ReconstructOptions& options) {
  return reconstruct_impl(points, nullptr, options);
}

Reconstruction reconstruct(std::vector<double>&& xyz, const ReconstructOptions& options) {
  try {
    if (xyz.size() % 3 != 0)
      throw Error(ErrorCode::invalid_argument, "reconstruct: " + std::to_string(xyz.size()) +
                                                   " coordinates are not a whole number of xyz triples");
    const PointView view(xyz.data(), xyz.size() / 3);
    return reconstruct_impl(view, &xyz, options);
  } catch (...) {
    release(xyz);  // the contract: handed over means gone, whichever way the call ends
    throw;
  }
}

std::vector<std::string> result_warnings(const ReconstructDiagnostics& d, std::size_t input_points, std::size_t triangles) {
  std::vector<std::string> w;
  const SiteFacesDiagnostics& f = d.faces;
  auto counted = [](std::size_t count, const char* noun) {  // "1 loop", "2 loops"
    return std::to_string(count) + " " + noun + (count == 1 ? "" : "s");
  };
  const std::string at_hops = "subsample at " + counted(d.hops_used, "hop");
  // unused counts every input point that is no vertex of the mesh; merged duplicates lie on a
  // vertex and lose nothing, so they do not count here.
  const std::size_t lost = d.unused - std::min(d.unused, d.duplicates);
  // An empty input is no error (empty in, empty out), but an empty file or a wrong element is the
  // usual cause, so it is named rather than written as an empty mesh in silence.
  if (input_points == 0) w.push_back("the input holds no points: the mesh is empty");
  if (f.interior_loops > 0)
    w.push_back(counted(f.interior_loops, "boundary loop") +
                " of the mesh where the sample shows no boundary (diagnostics faces.interior_loops; " + at_hops +
                "): holes the local rules could not close, as left by noise larger than the spacing, "
                "undersampling or features sharper than the sampling resolves");
  // Sites without triangles are harmless where the reinsertion covers their surface (measured:
  // 1-2 such sites on correct meshes of libcgal-demo's mushroom and three_peaks vertices), so they
  // are named only where points are left out as well.
  if (f.isolated_sites > 0 && 200 * lost > input_points)
    w.push_back(counted(f.isolated_sites, "subsample site") +
                " in no triangle of the site mesh (diagnostics faces.isolated_sites): the surface near them is "
                "covered only by the reinsertion, or not at all");
  auto share = [&](std::size_t count) {  // "count of input_points input points (x.y%)"
    char pct[32];
    std::snprintf(pct, sizeof pct, "%.1f", 100.0 * static_cast<double>(count) / static_cast<double>(input_points));
    return std::to_string(count) + " of " + std::to_string(input_points) + " input points (" + pct + "%)";
  };
  if (input_points > 0 && 10 * d.duplicates > input_points) {
    w.push_back(share(d.duplicates) + " coincide with another point or lie within rounding of it and were merged (diagnostics "
                "duplicates): repeated points, or coordinates stored coarser than the sample's spacing");
  }
  if (triangles > 0 && 50 * d.long_sides > 3 * triangles) {
    char pct[32];
    std::snprintf(pct, sizeof pct, "%.1f", 100.0 * static_cast<double>(d.long_sides) / static_cast<double>(3 * triangles));
    w.push_back(std::to_string(d.long_sides) + " of " + std::to_string(3 * triangles) + " triangle sides (" + pct +
                "%) are longer than the neighbourhood graph's reach c max(phi) (diagnostics long_sides; " + at_hops +
                "): triangles that bridge the sample, as left by a sample too sparse for its curvature, noise or "
                "features sharper than the sampling resolves");
  }
  // Separate surfaces count too when the graph joins them. Measured, two parallel squares (20 000
  // points): 4 spacings apart warned of (their rims' larger phi reaches across), 6 and 8 not.
  if (d.split_components > 0)
    w.push_back(counted(d.split_components, "component") +
                " of the mesh more than the neighbourhood graph has among them (diagnostics split_components; " + at_hops +
                "): pieces of one surface meshed apart, as left by parts thinner than the subsample resolves, "
                "or separate surfaces within a few spacings of each other");
  if (d.unflagged_loops > 0)
    w.push_back(counted(d.unflagged_loops, "boundary loop") +
                " of the mesh along which the sample shows (nearly) no boundary (diagnostics unflagged_loops; " + at_hops +
                "): holes the reinsertion left or kept open, as left by undersampling, noise or features sharper "
                "than the sampling resolves");
  if (input_points > 0 && 200 * lost > input_points) {
    w.push_back(share(lost) + ", duplicates not counted, are no vertex of the mesh (diagnostics unused_points, "
                "non_finite, outliers, degenerate): non-finite coordinates, outliers, points with a degenerate "
                "neighbourhood and points the reinsertion could not place");
  }
  return w;
}

}  // namespace lfsrecon
