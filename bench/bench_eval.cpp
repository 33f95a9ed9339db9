// Benchmarks of the evaluator on a 1M-face torus grid: mesh_topology against a baseline that
// counts edges in a std::map (the obvious implementation), and evaluate_mesh (topology + both
// error directions against a reference mesh). Shows that a 1M-face mesh is evaluated in seconds.
// Run: build/bench/bench_eval --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <utility>
#include <vector>

#include "lfsrecon/eval/evaluate.hpp"
#include "lfsrecon/eval/mesh_topology.hpp"

namespace {

using lfsrecon::index_t;
using lfsrecon::TriangleMesh;

TriangleMesh torus(int nu, int nv, double R = 1.0, double r = 0.3) {
  TriangleMesh m;
  const double pi = 3.14159265358979323846;
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      const double a = 2 * pi * i / nu, b = 2 * pi * j / nv;
      m.vertices.insert(m.vertices.end(), {(R + r * std::cos(b)) * std::cos(a), (R + r * std::cos(b)) * std::sin(a), r * std::sin(b)});
    }
  auto id = [&](int i, int j) { return static_cast<index_t>((i % nu) * nv + (j % nv)); };
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j)
      m.triangles.insert(m.triangles.end(), {id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j), id(i + 1, j + 1), id(i, j + 1)});
  return m;
}

const TriangleMesh& big() {
  static const TriangleMesh m = torus(1000, 500);  // 1,000,000 faces
  return m;
}

// Baseline: boundary and non-manifold edge counts from a std::map keyed by the sorted edge.
void BM_TopologyMapBaseline(benchmark::State& state) {
  const TriangleMesh& m = big();
  for (auto _ : state) {
    std::map<std::pair<index_t, index_t>, int> count;
    for (std::size_t f = 0; f < m.triangle_count(); ++f)
      for (int k = 0; k < 3; ++k) ++count[std::minmax(m.triangles[3 * f + k], m.triangles[3 * f + (k + 1) % 3])];
    std::size_t boundary = 0, nonmanifold = 0;
    for (const auto& [e, c] : count) {
      boundary += c == 1;
      nonmanifold += c > 2;
    }
    benchmark::DoNotOptimize(boundary + nonmanifold);
  }
  state.counters["faces"] = static_cast<double>(m.triangle_count());
}
BENCHMARK(BM_TopologyMapBaseline)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);

void BM_MeshTopology(benchmark::State& state) {
  const TriangleMesh& m = big();
  for (auto _ : state) {
    const auto t = lfsrecon::mesh_topology(m);
    benchmark::DoNotOptimize(t.euler_characteristic);
  }
  state.counters["faces"] = static_cast<double>(m.triangle_count());
}
BENCHMARK(BM_MeshTopology)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

// Full evaluation: topology, points_used, mesh -> reference (5.5M samples) and reference -> mesh
// against a coarser torus of the same shape.
void BM_EvaluateMesh(benchmark::State& state) {
  const TriangleMesh& m = big();
  static const TriangleMesh ref = torus(400, 200);
  lfsrecon::EvalOptions o;
  o.reference_mesh = &ref;
  o.points = lfsrecon::PointView(m.vertices.data(), m.vertex_count());
  for (auto _ : state) {
    const auto e = lfsrecon::evaluate_mesh(m, o);
    benchmark::DoNotOptimize(e.surface_to_mesh->max);
  }
  state.counters["faces"] = static_cast<double>(m.triangle_count());
}
BENCHMARK(BM_EvaluateMesh)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
