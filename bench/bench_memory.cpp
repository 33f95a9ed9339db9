// Peak memory of reconstruct() per input point, and the input generator of the scaling runs.
//
//   bench_memory --generate N OUT.ply [SEED]
//     writes exactly N points of the torus R = 1, r = 0.3 (the fixtures' default) as binary PLY with
//     float x y z only: a jittered grid in the (tube angle, ring angle) parameters whose rows hold
//     a number of points proportional to their length, so the density is uniform in area; every
//     point moves by up to +-1/4 of its cell in each parameter (seeded hash per point), odd rows are
//     staggered by half a cell. Spacing h = sqrt(area / N) in both directions, no two points closer
//     than about h / 2: near-blue-noise quality at O(N) time and O(1) memory (chunks of 2^20
//     points), ~1 s per 10M points, where the Poisson-disk sampler needs 16 N candidates (48 bytes
//     each: 23 GB at 30M points). tools/scale_run.sh uses it for the 1M / 10M / 30M runs.
//   bench_memory [benchmark flags]
//     BM_reconstruct_peak: the whole reconstruction of a 1e5-point jittered torus; counters
//     peak_B_per_point (VmHWM reached during the call minus the resident size before it, by the
//     input size; Linux only: the peak is reset through /proc/self/clear_refs) and the stage
//     times. Memory is not timing noise: the counter is the figure to compare between builds.
//     input:0 / 1 view float / double xyz, input:2 double xyz handed over (what the CLI does).
//     Compare them one per process (--benchmark_filter=input:N): even after malloc_trim a run
//     reuses heap pages the previous one left resident.
// Thread-safety: single-threaded driver; the library runs in the default arena.
#include <benchmark/benchmark.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#if defined(__GLIBC__)
#include <malloc.h>
#endif
#include <numbers>
#include <string>
#include <vector>

#include "lfsrecon/mesh/reconstruct.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"

namespace {

constexpr double kR = 1.0, kTube = 0.3;

// Rows of the grid: row i (tube angle) holds count[i] points, counts summing to exactly n
// (largest remainder of n times the row's share of the area).
struct TorusGrid {
  std::vector<std::uint64_t> count, first;
  explicit TorusGrid(std::uint64_t n) {
    const double area = 4.0 * std::numbers::pi * std::numbers::pi * kR * kTube;
    const double h = std::sqrt(area / static_cast<double>(n));
    std::uint64_t rows = std::max<std::uint64_t>(4, 2 * static_cast<std::uint64_t>(std::llround(std::numbers::pi * kTube / h)));
    std::vector<double> share(rows), rem(rows);
    double total = 0;
    for (std::uint64_t i = 0; i < rows; ++i) {
      const double theta = 2.0 * std::numbers::pi * (static_cast<double>(i) + 0.5) / static_cast<double>(rows);
      share[i] = kR + kTube * std::cos(theta);
      total += share[i];
    }
    count.resize(rows);
    std::uint64_t sum = 0;
    for (std::uint64_t i = 0; i < rows; ++i) {
      const double want = static_cast<double>(n) * share[i] / total;
      count[i] = static_cast<std::uint64_t>(std::floor(want));
      rem[i] = want - static_cast<double>(count[i]);
      sum += count[i];
    }
    // Hand out the remaining points to the largest remainders (ties: lower row), deterministic.
    std::vector<std::uint64_t> order(rows);
    for (std::uint64_t i = 0; i < rows; ++i) order[i] = i;
    std::sort(order.begin(), order.end(), [&](std::uint64_t a, std::uint64_t b) { return rem[a] != rem[b] ? rem[a] > rem[b] : a < b; });
    for (std::uint64_t t = 0; sum < n; ++t, ++sum) ++count[order[t % rows]];
    first.assign(rows + 1, 0);
    for (std::uint64_t i = 0; i < rows; ++i) first[i + 1] = first[i] + count[i];
  }
};

double unit(std::uint64_t seed, std::uint64_t i, std::uint64_t which) {
  const std::uint64_t x = lfsrecon::splitmix64(lfsrecon::splitmix64(seed ^ (which * 0x9E3779B97F4A7C15ULL)) + i);
  return static_cast<double>(x >> 11) * (1.0 / 9007199254740992.0);
}

// Point `index` (0 <= index < n) of row `row`.
void torus_point(const TorusGrid& g, std::uint64_t row, std::uint64_t index, std::uint64_t seed, float* out) {
  const double rows = static_cast<double>(g.count.size());
  const std::uint64_t j = index - g.first[row];
  const double cols = static_cast<double>(g.count[row]);
  const double stagger = (row & 1U) ? 0.5 : 0.0;
  const double theta = 2.0 * std::numbers::pi * (static_cast<double>(row) + 0.5 + 0.5 * (unit(seed, index, 1) - 0.5)) / rows;
  const double phi = 2.0 * std::numbers::pi * (static_cast<double>(j) + 0.5 + stagger + 0.5 * (unit(seed, index, 2) - 0.5)) / cols;
  const double ring = kR + kTube * std::cos(theta);
  out[0] = static_cast<float>(ring * std::cos(phi));
  out[1] = static_cast<float>(ring * std::sin(phi));
  out[2] = static_cast<float>(kTube * std::sin(theta));
}

// Fills xyz (3 floats per point) with points [begin, end) of the grid.
void torus_points(const TorusGrid& g, std::uint64_t begin, std::uint64_t end, std::uint64_t seed, float* xyz) {
  tbb::parallel_for(tbb::blocked_range<std::uint64_t>(begin, end, 16384), [&](const tbb::blocked_range<std::uint64_t>& r) {
    std::uint64_t row = static_cast<std::uint64_t>(std::upper_bound(g.first.begin(), g.first.end(), r.begin()) - g.first.begin()) - 1;
    for (std::uint64_t i = r.begin(); i < r.end(); ++i) {
      while (i >= g.first[row + 1]) ++row;
      torus_point(g, row, i, seed, xyz + 3 * (i - begin));
    }
  });
}

int generate(std::uint64_t n, const char* path, std::uint64_t seed) {
  std::FILE* f = std::fopen(path, "wb");
  if (f == nullptr) {
    std::fprintf(stderr, "bench_memory: cannot write %s\n", path);
    return 1;
  }
  std::fprintf(f, "ply\nformat binary_little_endian 1.0\ncomment jittered-grid torus R = 1 r = 0.3, bench_memory --generate\n"
                  "element vertex %llu\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
               static_cast<unsigned long long>(n));
  const TorusGrid g(n);
  constexpr std::uint64_t kChunk = 1U << 20;
  std::vector<float> buf(3 * kChunk);
  for (std::uint64_t b = 0; b < n; b += kChunk) {
    const std::uint64_t e = std::min(n, b + kChunk);
    torus_points(g, b, e, seed, buf.data());
    if (std::fwrite(buf.data(), sizeof(float), 3 * (e - b), f) != 3 * (e - b)) {
      std::fprintf(stderr, "bench_memory: write error on %s\n", path);
      std::fclose(f);
      return 1;
    }
  }
  if (std::fclose(f) != 0) {
    std::fprintf(stderr, "bench_memory: write error on %s\n", path);
    return 1;
  }
  return 0;
}

long status_kib(const char* key) {
  std::ifstream f("/proc/self/status");
  std::string line;
  const std::size_t len = std::strlen(key);
  while (std::getline(f, line))
    if (line.compare(0, len, key) == 0) return std::stol(line.substr(len));
  return -1;
}

// input: 0 a view of float xyz, 1 a view of double xyz, 2 double xyz handed over
// (reconstruct(std::vector<double>&&) frees it before the kNN stage). The resident size before the
// call includes the input, so for 2 the peak above it is what the CLI adds to its input.
void BM_reconstruct_peak(benchmark::State& state) {
  const auto n = static_cast<std::uint64_t>(state.range(0));
  const long input = state.range(1);
  const TorusGrid g(n);
  std::vector<float> xyz(3 * n);
  torus_points(g, 0, n, 1, xyz.data());
  const std::vector<double> xyz_d(xyz.begin(), xyz.end());
  double peak = 0;
  for (auto _ : state) {
    std::vector<double> given = input == 2 ? xyz_d : std::vector<double>();
#if defined(__GLIBC__)
    malloc_trim(0);  // the previous run's freed heap would otherwise hide this run's peak
#endif
    const long before = status_kib("VmRSS:");
    { std::ofstream("/proc/self/clear_refs") << "5"; }
    lfsrecon::Reconstruction r = input == 0   ? lfsrecon::reconstruct(lfsrecon::PointView(xyz.data(), n))
                                 : input == 1 ? lfsrecon::reconstruct(lfsrecon::PointView(xyz_d.data(), n))
                                              : lfsrecon::reconstruct(std::move(given));
    benchmark::DoNotOptimize(r.mesh.triangles.data());
    const long hwm = status_kib("VmHWM:");
    if (before >= 0 && hwm >= 0) peak = static_cast<double>(hwm - before) * 1024.0 / static_cast<double>(n);
  }
  state.counters["peak_B_per_point"] = peak;
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(n));
}
BENCHMARK(BM_reconstruct_peak)
    ->ArgsProduct({{100000}, {0, 1, 2}})
    ->ArgNames({"n", "input"})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 4 && std::strcmp(argv[1], "--generate") == 0) {
    const std::uint64_t n = std::strtoull(argv[2], nullptr, 10);
    const std::uint64_t seed = argc >= 5 ? std::strtoull(argv[4], nullptr, 10) : 1;
    if (n < 16) {
      std::fprintf(stderr, "bench_memory: --generate N OUT.ply [SEED] needs N >= 16\n");
      return 1;
    }
    return generate(n, argv[3], seed);
  }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
