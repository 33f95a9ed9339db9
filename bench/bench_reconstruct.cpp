// End-to-end reconstruction (kNN to mesh, I/O excluded) on blue-noise samples of a torus and a
// hemisphere, n = 1e5 and 1e6, with 1 and 2 threads in the same run. Per-stage seconds are
// reported as counters (knn_s, lfs_s, ..., reinsert_s), so the table shows where the time goes;
// the 1-thread run is the baseline for the parallel speed-up; `seq_reinsert:1` runs the
// reinsertion sequentially (region_points = 0), the baseline of the region-parallel one in the
// same run. Samples are generated once per (shape, n) outside the timed loop.
// BM_InputOrder: the torus at 1e6 points in the sampler's order and shuffled, each with and
// without ReconstructOptions::reorder_spatially - the working copy in spatial order against the
// stages reading the input's order, in the same run.
// Run: bench_reconstruct --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>

#include <algorithm>
#include <map>
#include <random>
#include <utility>
#include <vector>

#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/mesh/reconstruct.hpp"
#include "lfsrecon/sample/surface_sample.hpp"

namespace {

using namespace lfsrecon;

const SurfaceSample& fixture(Shape shape, std::size_t n) {
  static std::map<std::pair<int, std::size_t>, SurfaceSample> cache;
  auto key = std::make_pair(static_cast<int>(shape), n);
  auto it = cache.find(key);
  if (it == cache.end()) {
    SampleOptions o;
    o.n = n;
    o.sampling = Sampling::blue;
    o.seed = 7;
    o.compute_sampling_radius = false;
    it = cache.emplace(key, sample_surface(ShapeParams{shape, 0, 0, 0}, o)).first;
  }
  return it->second;
}

void BM_Reconstruct(benchmark::State& state, Shape shape) {
  const std::size_t n = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  ReconstructOptions options;
  if (state.range(2) != 0) options.reinsert.region_points = 0;
  const SurfaceSample& s = fixture(shape, n);
  const PointView view = s.cloud.view();
  std::map<std::string, double> stage_seconds;
  std::size_t triangles = 0, loops = 0, unused = 0;
  for (auto _ : state) {
    const Reconstruction r = run_with_threads(threads, [&] { return reconstruct(view, options); });
    for (const StageTime& t : r.stages) stage_seconds[t.name] += t.seconds;
    triangles = r.mesh.triangle_count();
    loops = r.boundary_loops.size();
    unused = r.diagnostics.unused;
    benchmark::DoNotOptimize(r.mesh.triangles.data());
  }
  const double iterations = static_cast<double>(state.iterations());
  for (const auto& [name, seconds] : stage_seconds) state.counters[name + "_s"] = seconds / iterations;
  state.counters["triangles"] = static_cast<double>(triangles);
  state.counters["loops"] = static_cast<double>(loops);
  state.counters["unused"] = static_cast<double>(unused);
  state.counters["points_per_s"] = benchmark::Counter(static_cast<double>(n), benchmark::Counter::kIsIterationInvariantRate);
}

// The torus sample with its points in a fixed random order (cached).
const std::vector<double>& shuffled_torus(std::size_t n) {
  static std::map<std::size_t, std::vector<double>> cache;
  auto it = cache.find(n);
  if (it != cache.end()) return it->second;
  const PointView v = fixture(Shape::torus, n).cloud.view();
  std::vector<std::size_t> perm(v.size());
  for (std::size_t i = 0; i < perm.size(); ++i) perm[i] = i;
  std::mt19937_64 rng(11);
  std::shuffle(perm.begin(), perm.end(), rng);
  std::vector<double> xyz(3 * v.size());
  for (std::size_t i = 0; i < perm.size(); ++i)
    for (int d = 0; d < 3; ++d) xyz[3 * i + static_cast<std::size_t>(d)] = v.coord(perm[i], d);
  return cache.emplace(n, std::move(xyz)).first->second;
}

void BM_InputOrder(benchmark::State& state) {
  const std::size_t n = static_cast<std::size_t>(state.range(0));
  const bool shuffled = state.range(1) != 0;
  ReconstructOptions options;
  options.reorder_spatially = state.range(2) != 0;
  const PointView view = shuffled ? PointView(shuffled_torus(n).data(), n) : fixture(Shape::torus, n).cloud.view();
  std::size_t triangles = 0;
  for (auto _ : state) {
    const Reconstruction r = run_with_threads(2, [&] { return reconstruct(view, options); });
    triangles = r.mesh.triangle_count();
    benchmark::DoNotOptimize(r.mesh.triangles.data());
  }
  state.counters["triangles"] = static_cast<double>(triangles);
  state.counters["points_per_s"] = benchmark::Counter(static_cast<double>(n), benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_InputOrder)
    ->ArgsProduct({{1000000L}, {0L, 1L}, {0L, 1L}})
    ->ArgNames({"n", "shuffled", "reorder"})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(2);

void args(benchmark::internal::Benchmark* b) {
  for (long n : {100000L, 1000000L})
    for (long t : {1L, 2L}) b->Args({n, t, 0});
  b->Args({1000000L, 2L, 1L});
  b->ArgNames({"n", "threads", "seq_reinsert"})->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
}

BENCHMARK_CAPTURE(BM_Reconstruct, torus, Shape::torus)->Apply(args);
BENCHMARK_CAPTURE(BM_Reconstruct, hemisphere, Shape::hemisphere)->Apply(args);

}  // namespace

BENCHMARK_MAIN();
