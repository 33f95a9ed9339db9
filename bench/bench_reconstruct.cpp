// End-to-end reconstruction (kNN to mesh, I/O excluded) on blue-noise samples of a torus and a
// hemisphere, n = 1e5 and 1e6, with 1 and 2 threads in the same run. Per-stage seconds are
// reported as counters (knn_s, lfs_s, ..., reinsert_s), so the table shows where the time goes;
// the 1-thread run is the baseline for the parallel speed-up; `seq_reinsert:1` runs the
// reinsertion sequentially (region_points = 0), the baseline of the region-parallel one in the
// same run. Samples are generated once per (shape, n) outside the timed loop.
// Run: bench_reconstruct --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>

#include <map>
#include <utility>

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
