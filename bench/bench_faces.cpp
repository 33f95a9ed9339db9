// Benchmarks of steps 5-7 (certified adjacencies, umbrella faces, reinsertion) on a jittered
// Fibonacci sphere, with steps 1-4 computed once per size by the library's own stages. Baseline in
// the same run: all_knn (k = 16, the pipeline's first and usually dominant step); every stage
// reports its time as a ratio to that baseline (counter "x_knn") and per point ("ns_per_point").
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <map>
#include <memory>
#include <numbers>
#include <vector>

#include "lfsrecon/adjacency/site_adjacency.hpp"
#include "lfsrecon/faces/site_faces.hpp"
#include "lfsrecon/graph/neighbourhood_graph.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/lfs/estimate_lfs.hpp"
#include "lfsrecon/reinsert/reinsert_points.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"
#include "lfsrecon/voronoi/graph_voronoi.hpp"

namespace {

struct Input {
  std::vector<double> xyz;
  lfsrecon::KnnResult knn;
  lfsrecon::LfsResult lfs;
  lfsrecon::NeighbourhoodGraph graph;
  lfsrecon::SubsampleResult sub;
  lfsrecon::GraphVoronoi vor;
  lfsrecon::SiteAdjacency adj;
  lfsrecon::SiteMesh mesh;
  double knn_seconds = 0;
  lfsrecon::PointView view() const { return lfsrecon::PointView(xyz.data(), xyz.size() / 3); }
};

double seconds_of(auto&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

const Input& input(std::size_t n) {
  static std::map<std::size_t, std::unique_ptr<Input>> cache;
  auto& slot = cache[n];
  if (slot) return *slot;
  slot = std::make_unique<Input>();
  Input& in = *slot;
  const double ga = std::numbers::pi * (3.0 - std::sqrt(5.0)), h = std::sqrt(4 * std::numbers::pi / static_cast<double>(n));
  for (std::size_t i = 0; i < n; ++i) {
    const double z = 1.0 - (2.0 * static_cast<double>(i) + 1.0) / static_cast<double>(n);
    const double r = std::sqrt(1 - z * z), a = ga * static_cast<double>(i);
    Eigen::Vector3d x(r * std::cos(a), r * std::sin(a), z);
    auto j = [&](std::uint64_t k) { return static_cast<double>(lfsrecon::splitmix64(k) >> 11) * 0x1.0p-53 - 0.5; };
    x = (x + 0.25 * h * Eigen::Vector3d(j(3 * i), j(3 * i + 1), j(3 * i + 2))).normalized();
    in.xyz.insert(in.xyz.end(), {x[0], x[1], x[2]});
  }
  const auto pts = in.view();
  in.knn_seconds = seconds_of([&] { in.knn = lfsrecon::all_knn(pts, {16, lfsrecon::KnnMethod::kdtree}); });
  in.lfs = lfsrecon::estimate_lfs(pts, in.knn);
  in.graph = lfsrecon::neighbourhood_graph(pts, in.lfs.phi, &in.knn);
  const auto prio = lfsrecon::coordinate_priorities(pts);
  lfsrecon::HopStableOptions ho;
  ho.priorities = prio;
  in.sub = lfsrecon::hop_stable_subsample(in.graph.graph, ho);
  lfsrecon::GraphVoronoiOptions vo;
  vo.priorities = prio;
  in.vor = lfsrecon::graph_voronoi(in.graph.graph, in.sub.sites, pts, vo);
  in.adj = lfsrecon::site_adjacency(in.graph.graph, in.sub.sites, in.vor.owner);
  in.mesh = lfsrecon::site_faces(pts, in.lfs.normals, in.adj, in.lfs.is_boundary);
  return in;
}

void report(benchmark::State& state, const Input& in, double total_seconds) {
  const double per_iter = total_seconds / static_cast<double>(state.iterations());
  const double n = static_cast<double>(in.xyz.size() / 3);
  state.counters["x_knn"] = per_iter / in.knn_seconds;
  state.counters["ns_per_point"] = per_iter / n * 1e9;
  state.counters["sites"] = static_cast<double>(in.sub.sites.size());
}

void BM_KnnBaseline(benchmark::State& state) {
  const Input& in = input(static_cast<std::size_t>(state.range(0)));
  double total = 0;
  for (auto _ : state) total += seconds_of([&] { benchmark::DoNotOptimize(lfsrecon::all_knn(in.view(), {16, lfsrecon::KnnMethod::kdtree})); });
  report(state, in, total);
}

void BM_SiteAdjacency(benchmark::State& state) {
  const Input& in = input(static_cast<std::size_t>(state.range(0)));
  double total = 0;
  for (auto _ : state)
    total += seconds_of([&] { benchmark::DoNotOptimize(lfsrecon::site_adjacency(in.graph.graph, in.sub.sites, in.vor.owner)); });
  report(state, in, total);
}

void BM_SiteFaces(benchmark::State& state) {
  const Input& in = input(static_cast<std::size_t>(state.range(0)));
  double total = 0;
  for (auto _ : state)
    total += seconds_of([&] { benchmark::DoNotOptimize(lfsrecon::site_faces(in.view(), in.lfs.normals, in.adj, in.lfs.is_boundary)); });
  report(state, in, total);
  state.counters["site_triangles"] = static_cast<double>(in.mesh.triangles.size());
}

void BM_Reinsert(benchmark::State& state) {
  const Input& in = input(static_cast<std::size_t>(state.range(0)));
  double total = 0;
  std::size_t used = 0;
  for (auto _ : state)
    total += seconds_of([&] {
      const auto out = lfsrecon::reinsert_points(in.view(), in.graph.graph, in.vor.owner, in.vor.hop, in.mesh);
      used = out.used_points;
    });
  report(state, in, total);
  state.counters["used_fraction"] = static_cast<double>(used) / static_cast<double>(in.xyz.size() / 3);
}

BENCHMARK(BM_KnnBaseline)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK(BM_SiteAdjacency)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_SiteFaces)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_Reinsert)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond)->Iterations(2);

}  // namespace

BENCHMARK_MAIN();
