// Benchmark of the φ stage (estimate_lfs) on n = 1e6 points of a sphere (Fibonacci spiral with
// jitter), k = 16, kNN computed once outside the timed loop. Compared in the same run with a naive
// version of the same algorithm: iterative eigen solver, polygons in heap std::vector per point,
// no security-radius exit (clips by all k), every predicate on the exact expansion path (no filter),
// atan2 + std::sort for the angular test. Reports points/s; the ratio is naive time / fast time.
// cpu_ns_per_point is the process CPU time (all threads) per point: on a shared, oversubscribed
// machine wall-clock rates drop with the load, while this stays near the idle-machine cost
// (idle-machine rate on T threads is about T / cpu_ns_per_point, less the serial parts).
// Run: bench_lfs --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <ctime>
#include <random>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/lfs/estimate_lfs.hpp"
#include "lfsrecon/lfs/predicates.hpp"

namespace {

using namespace lfsrecon;

double process_cpu_ns() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) * 1e9 + static_cast<double>(t.tv_nsec);
}
using detail::HalfPlane;

constexpr double kPi = 3.14159265358979323846;

struct Fixture {
  std::vector<double> xyz;
  KnnResult knn;
  std::size_t n = 0;
};

const Fixture& fixture() {
  static const Fixture f = [] {
    Fixture x;
    x.n = 1000000;
    // Fibonacci lattice (locally near-hexagonal), each point displaced in its tangent plane by up
    // to 0.15 spacings so that no configuration is exactly degenerate.
    std::mt19937_64 rng(1);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    const double golden = kPi * (3.0 - std::sqrt(5.0));
    const double h = std::sqrt(4 * kPi / static_cast<double>(x.n)), jitter = 0.15 * h;
    for (std::size_t i = 0; i < x.n; ++i) {
      const double z = 1.0 - (static_cast<double>(i) + 0.5) * 2.0 / static_cast<double>(x.n);
      const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
      const double t = golden * static_cast<double>(i);
      Eigen::Vector3d p(r * std::cos(t), r * std::sin(t), z);
      p += jitter * Eigen::Vector3d(u(rng), u(rng), u(rng));
      p.normalize();
      x.xyz.insert(x.xyz.end(), {p.x(), p.y(), p.z()});
    }
    KnnOptions o;
    o.k = 16;
    x.knn = all_knn(PointView(x.xyz.data(), x.n), o);
    return x;
  }();
  return f;
}

// ---- the naive baseline ----
struct NaiveVertex {
  int i, j;  // defining half-planes (consecutive edges)
};

double naive_point(const PointView& pts, const KnnResult& knn, std::size_t s) {
  const std::size_t k = knn.k;
  std::vector<Eigen::Vector3d> q;
  std::vector<double> d2;
  const Eigen::Vector3d sp = pts.point(s);
  for (std::size_t j = 0; j < k; ++j) {
    const index_t idx = knn.indices[s * k + j];
    if (idx == invalid_index) break;
    const Eigen::Vector3d d = pts.point(idx) - sp;
    q.push_back(d);
    d2.push_back(d.x() * d.x() + d.y() * d.y() + d.z() * d.z());
  }
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& v : q) c += v;
  c /= static_cast<double>(q.size() + 1);
  Eigen::Matrix3d cov = c * c.transpose();
  for (const auto& v : q) cov += (v - c) * (v - c).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
  const Eigen::Vector3d n = es.eigenvectors().col(0);
  const Eigen::Vector3d u = n.unitOrthogonal(), v = n.cross(u);
  std::vector<HalfPlane> planes;
  const double box = 4.0 * std::sqrt(d2.back());
  planes.push_back({1, 0, box});
  planes.push_back({0, 1, box});
  planes.push_back({-1, 0, box});
  planes.push_back({0, -1, box});
  std::vector<int> poly = {0, 1, 2, 3};
  for (std::size_t j = 0; j < q.size(); ++j) {
    if (d2[j] == 0) continue;
    planes.push_back({q[j].dot(u), q[j].dot(v), 0.5 * d2[j]});
    const int kk = static_cast<int>(planes.size()) - 1;
    std::vector<int> sgn(poly.size());
    for (std::size_t t = 0; t < poly.size(); ++t)
      sgn[t] = detail::det3_sign_exact(planes[poly[t]], planes[poly[(t + 1) % poly.size()]], planes[kk]);
    std::vector<int> out;
    const std::size_t m = poly.size();
    bool any_out = false;
    for (int x : sgn) any_out |= x < 0;
    if (!any_out) continue;
    for (std::size_t t = 0; t < m; ++t) {  // edge t+1 runs from vertex t to vertex t+1
      const bool in_a = sgn[t] > 0, in_b = sgn[(t + 1) % m] > 0;
      if (in_a) out.push_back(poly[(t + 1) % m]);
      if (in_a && !in_b) out.push_back(kk);
      if (!in_a && in_b) out.push_back(poly[(t + 1) % m]);
    }
    // Rotate so that the sequence is a proper cycle of edges without duplicates.
    std::vector<int> cyc;
    for (int e : out)
      if (cyc.empty() || cyc.back() != e) cyc.push_back(e);
    if (cyc.size() > 1 && cyc.front() == cyc.back()) cyc.pop_back();
    poly = cyc;
  }
  // Angular test with atan2 + sort (result unused by φ for closed input, computed for parity).
  std::vector<double> ang;
  for (std::size_t j = 0; j < q.size(); ++j) ang.push_back(std::atan2(q[j].dot(v), q[j].dot(u)));
  std::sort(ang.begin(), ang.end());
  double gap = ang.front() + 2 * kPi - ang.back();
  for (std::size_t j = 1; j < ang.size(); ++j) gap = std::max(gap, ang[j] - ang[j - 1]);
  benchmark::DoNotOptimize(gap);
  double r2 = 0;
  for (std::size_t t = 0; t < poly.size(); ++t) {
    const HalfPlane& a = planes[poly[t]];
    const HalfPlane& b = planes[poly[(t + 1) % poly.size()]];
    const double d = a.ax * b.ay - a.ay * b.ax;
    const double x = (a.b * b.ay - b.b * a.ay) / d, y = (a.ax * b.b - b.ax * a.b) / d;
    r2 = std::max(r2, x * x + y * y);
  }
  return std::sqrt(r2);
}

void BM_EstimateLfs(benchmark::State& state) {
  const Fixture& f = fixture();
  const int threads = static_cast<int>(state.range(0));
  const PointView view(f.xyz.data(), f.n);
  LfsResult res;
  const double cpu0 = process_cpu_ns();
  for (auto _ : state) {
    res = run_with_threads(threads, [&] { return estimate_lfs(view, f.knn, {}); });
    benchmark::DoNotOptimize(res.phi.data());
  }
  state.counters["cpu_ns_per_point"] =
      (process_cpu_ns() - cpu0) / (static_cast<double>(state.iterations()) * static_cast<double>(f.n));
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * static_cast<std::int64_t>(f.n));
  state.counters["threads"] = threads;
  state.counters["mean_neighbours_clipped"] =
      static_cast<double>(res.diagnostics.neighbours_processed) / static_cast<double>(f.n);
  state.counters["uncertified"] = static_cast<double>(res.diagnostics.uncertified);
  state.counters["boundary"] = static_cast<double>(res.diagnostics.boundary);
}

void BM_NaiveLfs(benchmark::State& state) {
  const Fixture& f = fixture();
  const int threads = static_cast<int>(state.range(0));
  const PointView view(f.xyz.data(), f.n);
  // The naive version is slow: time it on the first 200k points (rate is per point either way).
  const std::size_t m = 200000;
  std::vector<double> phi(m);
  const double cpu0 = process_cpu_ns();
  for (auto _ : state) {
    run_with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 512), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) phi[i] = naive_point(view, f.knn, i);
      });
    });
    benchmark::DoNotOptimize(phi.data());
  }
  state.counters["cpu_ns_per_point"] =
      (process_cpu_ns() - cpu0) / (static_cast<double>(state.iterations()) * static_cast<double>(m));
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * static_cast<std::int64_t>(m));
  state.counters["threads"] = threads;
  // Sanity: the naive φ agrees with the fast stage (same exact cell; eigen solvers differ in ulps).
  const LfsResult fast = estimate_lfs(view, f.knn, {});
  double worst = 0;  // over cells the guard left alone (the naive version has no H_s)
  for (std::size_t i = 0; i < m; i += 7)
    if (fast.status[i] == CellStatus::ok) worst = std::max(worst, std::fabs(phi[i] / fast.phi[i] - 1));
  state.counters["max_rel_diff_vs_fast"] = worst;
}

}  // namespace

BENCHMARK(BM_EstimateLfs)->Arg(2)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_NaiveLfs)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

BENCHMARK_MAIN();
