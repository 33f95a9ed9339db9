// Benchmarks for steps 2-4 (neighbourhood graph, k-hop-stable subsample, graph Voronoi diagram) on
// a jittered planar lattice generated here (spacing 1, jitter +-0.35, phi = 0.75 = a typical Voronoi
// circumradius of such a lattice, c = 2.5, k_hop = 3). Each benchmark times the library's parallel
// stage and, in the same run, its baseline (graph: tree-only queries; subsample and Voronoi: the
// sequential reference), and reports the ratio baseline / parallel. Threads: a task_arena of 1 or 2.
// The kNN rows (k = 16) are computed here with nanoflann so the bench does not depend on the kNN
// stage. Args: {n, threads}.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <random>
#include <vector>

#include <nanoflann.hpp>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/graph/neighbourhood_graph.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"
#include "lfsrecon/voronoi/graph_voronoi.hpp"

namespace {
using namespace lfsrecon;
using Clock = std::chrono::steady_clock;

struct Adaptor {
  const std::vector<double>* xyz;
  [[nodiscard]] std::size_t kdtree_get_point_count() const { return xyz->size() / 3; }
  [[nodiscard]] double kdtree_get_pt(std::size_t i, std::size_t d) const { return (*xyz)[3 * i + d]; }
  template <class B>
  bool kdtree_get_bbox(B&) const {
    return false;
  }
};

struct Data {
  std::vector<double> xyz;
  std::vector<double> phi;
  KnnResult knn;
  CsrGraph graph;
  std::vector<std::uint64_t> prio;
  std::vector<index_t> sites;
};

const Data& data(std::size_t n) {
  static std::map<std::size_t, std::unique_ptr<Data>> cache;
  auto& slot = cache[n];
  if (slot) return *slot;
  slot = std::make_unique<Data>();
  Data& d = *slot;
  const auto side = static_cast<std::size_t>(std::ceil(std::sqrt(static_cast<double>(n))));
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> jit(-0.35, 0.35);
  for (std::size_t i = 0; i < side && d.xyz.size() < 3 * n; ++i) {
    for (std::size_t j = 0; j < side && d.xyz.size() < 3 * n; ++j) {
      d.xyz.insert(d.xyz.end(), {double(i) + jit(rng), double(j) + jit(rng), 0.0});
    }
  }
  d.phi.assign(n, 0.75);
  using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, Adaptor>, Adaptor, 3, index_t>;
  const Adaptor ad{&d.xyz};
  const Tree tree(3, ad, nanoflann::KDTreeSingleIndexAdaptorParams(16));
  const std::size_t k = 16;
  d.knn.k = k;
  d.knn.indices.resize(n * k);
  d.knn.dist2.resize(n * k);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 2048), [&](const tbb::blocked_range<std::size_t>& r) {
    std::vector<index_t> idx(k + 1);
    std::vector<double> dist(k + 1);
    std::vector<std::pair<double, index_t>> row;
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      tree.knnSearch(&d.xyz[3 * i], k + 1, idx.data(), dist.data());
      row.clear();
      for (std::size_t j = 0; j <= k; ++j) {
        if (idx[j] != i) row.emplace_back(dist[j], idx[j]);
      }
      std::sort(row.begin(), row.end());
      for (std::size_t j = 0; j < k; ++j) {
        d.knn.indices[i * k + j] = row[j].second;
        d.knn.dist2[i * k + j] = row[j].first;
      }
    }
  });
  d.graph = neighbourhood_graph(PointView(d.xyz.data(), n), d.phi, &d.knn).graph;
  d.prio = coordinate_priorities(PointView(d.xyz.data(), n));
  d.sites = hop_stable_subsample(d.graph, {3, 0, d.prio}).sites;
  return d;
}

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

void BM_NeighbourhoodGraph(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  const Data& d = data(n);
  const PointView pv(d.xyz.data(), n);
  double main_s = 0.0, base_s = 0.0;
  NeighbourhoodGraphDiagnostics diag;
  for (auto _ : state) {
    auto t0 = Clock::now();
    auto g = run_with_threads(threads, [&] { return neighbourhood_graph(pv, d.phi, &d.knn); });
    const double t = seconds_since(t0);
    state.SetIterationTime(t);
    main_s += t;
    diag = g.diagnostics;
    benchmark::DoNotOptimize(g.graph.neighbours.data());
    t0 = Clock::now();
    auto b = run_with_threads(threads, [&] { return neighbourhood_graph(pv, d.phi, nullptr); });
    base_s += seconds_since(t0);
    benchmark::DoNotOptimize(b.graph.neighbours.data());
  }
  const auto it = static_cast<double>(state.iterations());
  state.counters["tree_only_ms"] = 1e3 * base_s / it;
  state.counters["ratio_tree_only_vs_knn"] = base_s / main_s;
  state.counters["mean_degree"] = diag.mean_degree;
  state.counters["max_degree"] = static_cast<double>(diag.max_degree);
  state.counters["from_tree"] = static_cast<double>(diag.queries_from_tree);
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(n));
}

void BM_HopStableSubsample(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  const Data& d = data(n);
  double main_s = 0.0, base_s = 0.0;
  SubsampleDiagnostics diag;
  const HopStableOptions opt{3, 0, d.prio};
  for (auto _ : state) {
    auto t0 = Clock::now();
    auto r = run_with_threads(threads, [&] { return hop_stable_subsample(d.graph, opt); });
    const double t = seconds_since(t0);
    state.SetIterationTime(t);
    main_s += t;
    diag = r.diagnostics;
    t0 = Clock::now();
    auto s = hop_stable_subsample_sequential(d.graph, opt);
    base_s += seconds_since(t0);
    if (s.sites != r.sites) state.SkipWithError("parallel and sequential subsamples differ");
  }
  const auto it = static_cast<double>(state.iterations());
  state.counters["sequential_ms"] = 1e3 * base_s / it;
  state.counters["ratio_seq_vs_par"] = base_s / main_s;
  state.counters["sites"] = static_cast<double>(diag.sites);
  state.counters["rounds"] = static_cast<double>(diag.rounds);
  state.counters["ball_searches_per_point"] = static_cast<double>(diag.ball_searches) / static_cast<double>(n);
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(n));
}

void BM_GraphVoronoi(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  const Data& d = data(n);
  const PointView pv(d.xyz.data(), n);
  const GraphVoronoiOptions opt{d.prio};
  double main_s = 0.0, base_s = 0.0;
  GraphVoronoiDiagnostics diag;
  for (auto _ : state) {
    auto t0 = Clock::now();
    auto r = run_with_threads(threads, [&] { return graph_voronoi(d.graph, d.sites, pv, opt); });
    const double t = seconds_since(t0);
    state.SetIterationTime(t);
    main_s += t;
    diag = r.diagnostics;
    t0 = Clock::now();
    auto s = graph_voronoi_sequential(d.graph, d.sites, pv, opt);
    base_s += seconds_since(t0);
    if (s.owner != r.owner) state.SkipWithError("parallel and sequential diagrams differ");
  }
  const auto it = static_cast<double>(state.iterations());
  state.counters["sequential_ms"] = 1e3 * base_s / it;
  state.counters["ratio_seq_vs_par"] = base_s / main_s;
  state.counters["max_hop"] = static_cast<double>(diag.max_hop);
  state.counters["max_region"] = static_cast<double>(diag.max_region_size);
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(n));
}

void sizes(benchmark::internal::Benchmark* b) {
  for (const std::int64_t n : {100000, 1000000}) {
    for (const std::int64_t t : {1, 2}) b->Args({n, t});
  }
  b->ArgNames({"n", "threads"})->UseManualTime()->Unit(benchmark::kMillisecond);
}

BENCHMARK(BM_NeighbourhoodGraph)->Apply(sizes);
BENCHMARK(BM_HopStableSubsample)->Apply(sizes);
BENCHMARK(BM_GraphVoronoi)->Apply(sizes);

}  // namespace

BENCHMARK_MAIN();
