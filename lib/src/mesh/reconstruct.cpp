// Chains the stages of the reconstruction; see mesh/reconstruct.hpp.
// Non-finite input points are compacted away first, then clean_points removes duplicates and
// outliers (no stage sees any of them); `work` maps the working indices back to input indices at
// the end. Points whose φ is degenerate stay in the arrays but have no graph edges, hence no
// owner, and are skipped by reinsertion.
#include "lfsrecon/mesh/reconstruct.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "lfsrecon/clean/clean_points.hpp"
#include "lfsrecon/core/error.hpp"
#include "lfsrecon/lfs/restricted_voronoi_cell.hpp"

namespace lfsrecon {
namespace {

// Rough share of the total time of each stage, so that progress moves smoothly.
struct StagePlan {
  const char* name;
  double weight;
};
// Shares of the time, measured (1e6 blue-noise torus, 2 threads, 2026-12-13: knn 0.74 s, lfs
// 0.55, graph 0.35, subsample 0.31, voronoi 0.21, adjacency 0.24, faces 0.15, reinsert 2.45 of
// 5.0 s), so that a progress bar's time-left estimate is not off by the reinsertion's share.
constexpr StagePlan kStages[] = {{"knn", 0.15}, {"lfs", 0.11}, {"graph", 0.07}, {"subsample", 0.06},
                                 {"voronoi", 0.04}, {"adjacency", 0.05}, {"faces", 0.03}, {"reinsert", 0.49}};

class StageRunner {
 public:
  StageRunner(const ProgressCallback& progress, std::vector<StageTime>& times) : progress_(progress), times_(times) {}

  template <typename F>
  decltype(auto) run(std::size_t stage, F&& f) {
    report(kStages[stage].name, done_);
    const auto t0 = std::chrono::steady_clock::now();
    struct Finish {
      StageRunner* self; std::size_t stage; std::chrono::steady_clock::time_point t0;
      ~Finish() {
        const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        // A stage run again (adaptive hops) adds to its time and not to the progress.
        for (StageTime& st : self->times_)
          if (st.name == kStages[stage].name) {
            st.seconds += dt;
            return;
          }
        self->times_.push_back({kStages[stage].name, dt});
        self->done_ += kStages[stage].weight;
      }
    } finish{this, stage, t0};
    return f();
  }

  void report(const char* name, double fraction) const {
    if (progress_ && !progress_(name, std::min(1.0, fraction))) throw Error(ErrorCode::cancelled, std::string("cancelled during ") + name);
  }

 private:
  const ProgressCallback& progress_;
  std::vector<StageTime>& times_;
  double done_ = 0;
};

}  // namespace

Reconstruction reconstruct(const PointView& input, const ReconstructOptions& options) {
  Reconstruction out;
  const std::size_t n_in = input.size();
  if (n_in > std::numeric_limits<index_t>::max() - 1)
    throw Error(ErrorCode::resource, "reconstruct: more points than 32-bit indices address");
  out.diagnostics.points = n_in;
  out.mesh.vertices.resize(3 * n_in);
  for (std::size_t i = 0; i < n_in; ++i)
    for (int d = 0; d < 3; ++d) out.mesh.vertices[3 * i + static_cast<std::size_t>(d)] = input.coord(i, d);

  // Compact the finite points: `kept[j]` is the input index of working point j.
  std::vector<index_t> kept;
  kept.reserve(n_in);
  for (std::size_t i = 0; i < n_in; ++i) {
    const double* p = &out.mesh.vertices[3 * i];
    if (std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]))
      kept.push_back(static_cast<index_t>(i));
    else
      out.excluded.push_back(static_cast<index_t>(i));
  }
  out.diagnostics.non_finite = out.excluded.size();
  std::vector<double> compact;
  PointView points = input;
  if (kept.size() != n_in) {
    compact.resize(3 * kept.size());
    for (std::size_t j = 0; j < kept.size(); ++j)
      for (std::size_t d = 0; d < 3; ++d) compact[3 * j + d] = out.mesh.vertices[3 * kept[j] + d];
    points = PointView(compact.data(), kept.size());
  }
  const std::size_t n = points.size();

  out.phi.assign(n_in, std::numeric_limits<double>::quiet_NaN());
  out.normals.assign(3 * n_in, 0.0f);
  out.is_boundary.assign(n_in, 0);
  StageRunner runner(options.progress, out.stages);
  auto give_up = [&] {  // too few points for any surface: every input point excluded
    out.excluded.resize(n_in);
    for (std::size_t i = 0; i < n_in; ++i) out.excluded[i] = static_cast<index_t>(i);
    out.diagnostics.unused = n_in;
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
  CleanResult clean = runner.run(0, [&] { return clean_points(points, knn_options, options.clean); });
  out.diagnostics.duplicates = clean.duplicates;
  out.diagnostics.outliers = clean.outliers;
  out.diagnostics.clean = clean.diagnostics;
  // work[j]: input index of working point j.
  std::vector<index_t> work(clean.kept.size());
  for (std::size_t j = 0; j < work.size(); ++j) work[j] = kept[clean.kept[j]];
  for (std::size_t j = 0; j < clean.role.size(); ++j)
    if (clean.role[j] != PointRole::kept) out.excluded.push_back(kept[j]);
  points = clean.kept_points(points);
  std::vector<index_t>().swap(kept);
  if (points.size() < 3) return give_up();
  const KnnResult& knn = clean.knn;
  LfsResult lfs = runner.run(1, [&] { return estimate_lfs(points, knn, options.lfs); });
  out.diagnostics.lfs = lfs.diagnostics;
  // Degenerate points have NaN φ; the graph wants φ >= 0 everywhere and gives φ = 0 no edges of its
  // own (it may still be reached by a neighbour's ball, which is what makes sparse points usable).
  std::vector<double> graph_phi(lfs.phi);
  for (double& p : graph_phi)
    if (!std::isfinite(p)) p = 0.0;
  NeighbourhoodGraph graph = runner.run(2, [&] { return neighbourhood_graph(points, graph_phi, &knn, options.graph); });
  out.diagnostics.graph = graph.diagnostics;

  const std::vector<std::uint64_t> priorities = coordinate_priorities(points, options.seed);
  HopStableOptions hop_options;
  hop_options.seed = options.seed;
  hop_options.priorities = priorities;
  GraphVoronoiOptions voronoi_options;
  voronoi_options.priorities = priorities;
  // Steps 3-6; repeated with one hop less while the faces stage reports the sites too sparse for
  // the surface somewhere: open loops without boundary evidence, or sites no umbrella took (the
  // bunny's ears and the kitten's handle at 3 hops; never on the fixtures, where both are 0).
  SubsampleResult subsample;
  GraphVoronoi voronoi;
  SiteAdjacency adjacency;
  SiteMesh site_mesh;
  for (unsigned hops = options.hops;; --hops) {
    hop_options.hops = hops;
    out.diagnostics.hops_used = hops;
    subsample = runner.run(3, [&] { return hop_stable_subsample(graph.graph, hop_options); });
    voronoi = runner.run(4, [&] { return graph_voronoi(graph.graph, subsample.sites, points, voronoi_options); });
    adjacency = runner.run(5, [&] { return site_adjacency(graph.graph, subsample.sites, voronoi.owner, options.adjacency); });
    site_mesh = runner.run(6, [&] { return site_faces(points, lfs.normals, adjacency, lfs.is_boundary, options.faces); });
    const SiteFacesDiagnostics& fd = site_mesh.diagnostics;
    if (!options.adaptive_hops || hops <= 1 || (fd.interior_loops == 0 && fd.sites_absorbed == 0)) break;
  }
  out.diagnostics.subsample = subsample.diagnostics;
  out.diagnostics.sites = subsample.sites.size();
  out.diagnostics.voronoi = voronoi.diagnostics;
  out.diagnostics.adjacency = adjacency.diagnostics;
  out.diagnostics.faces = site_mesh.diagnostics;
  out.diagnostics.site_triangles = site_mesh.triangles.size();

  ReconstructedMesh mesh =
      runner.run(7, [&] { return reinsert_points(points, graph.graph, voronoi.owner, voronoi.hop, site_mesh, options.reinsert, lfs.normals, lfs.is_boundary); });
  out.diagnostics.reinsert = mesh.diagnostics;
  out.orientable = mesh.orientable;

  // Map working indices back to input indices.
  out.mesh.triangles.resize(mesh.mesh.triangles.size());
  for (std::size_t t = 0; t < mesh.mesh.triangles.size(); ++t) out.mesh.triangles[t] = work[mesh.mesh.triangles[t]];
  out.boundary_loops = std::move(mesh.boundary_loops);
  for (auto& loop : out.boundary_loops)
    for (index_t& v : loop) v = work[v];
  const std::size_t nw = work.size();
  std::vector<std::uint8_t> used(nw, 0);
  for (index_t v : mesh.mesh.triangles) used[v] = 1;
  std::size_t used_count = 0;
  for (std::size_t j = 0; j < nw; ++j) {
    const index_t i = work[j];
    out.phi[i] = lfs.phi[j];
    for (std::size_t d = 0; d < 3; ++d) out.normals[3 * i + d] = lfs.normals[3 * j + d];
    out.is_boundary[i] = lfs.is_boundary[j];
    if (lfs.status[j] == CellStatus::degenerate) {
      ++out.diagnostics.degenerate;
      if (!used[j]) out.excluded.push_back(i);
    }
    used_count += used[j];
  }
  out.diagnostics.unused = n_in - used_count;
  std::sort(out.excluded.begin(), out.excluded.end());
  runner.report("done", 1.0);
  return out;
}

}  // namespace lfsrecon
