// Benchmark of the cleaning stage (clean/clean_points.hpp) against the kNN it surrounds, on an
// area-uniform sample of a torus (R = 1, r = 0.3), n = 1e6 (1e5 too), k = 16, real time:
//   Knn            all_knn alone (the baseline: the stage the cleaning is part of)
//   ExactDups      exact_duplicates (the hash pass that runs before kNN)
//   NearDups       near_duplicates from a precomputed kNN (scan of the first column)
//   Outliers       find_outliers from a precomputed kNN (hops + PCA per point + neighbours' vote)
//   OutliersNoVote the same with vote_fraction = 1 (the criterion before the vote: its cost share)
//   CleanPoints    clean_points = ExactDups + Knn + NearDups + Outliers on clean input
// After the run a table prints each one's time as a percentage of Knn (medians over repetitions).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "lfsrecon/clean/clean_points.hpp"
#include "lfsrecon/knn/knn.hpp"

namespace {
using namespace lfsrecon;

const std::vector<double>& torus(std::size_t n) {
  static std::map<std::size_t, std::vector<double>> cache;
  auto it = cache.find(n);
  if (it != cache.end()) return it->second;
  std::mt19937_64 rng(12345);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double R = 1.0, r = 0.3;
  std::vector<double> xyz;
  xyz.reserve(3 * n);
  while (xyz.size() < 3 * n) {  // area-uniform by rejection on the tube angle
    const double a = 2 * std::numbers::pi * u(rng), b = 2 * std::numbers::pi * u(rng);
    if (u(rng) * (R + r) > R + r * std::cos(b)) continue;
    xyz.push_back((R + r * std::cos(b)) * std::cos(a));
    xyz.push_back((R + r * std::cos(b)) * std::sin(a));
    xyz.push_back(r * std::sin(b));
  }
  return cache.emplace(n, std::move(xyz)).first->second;
}

PointView view(std::size_t n) { return PointView(torus(n).data(), n); }

const KnnResult& knn_of(std::size_t n) {
  static std::map<std::size_t, KnnResult> cache;
  auto it = cache.find(n);
  if (it == cache.end()) it = cache.emplace(n, all_knn(view(n), KnnOptions{})).first;
  return it->second;
}

std::map<std::string, std::vector<double>> g_times;  // "name/n" -> seconds per iteration

template <typename F>
void timed(benchmark::State& state, const char* name, F&& f) {
  const std::size_t n = static_cast<std::size_t>(state.range(0));
  (void)view(n);
  double total = 0;
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(f(n));
    total += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  g_times[std::string(name) + "/" + std::to_string(n)].push_back(total / static_cast<double>(state.iterations()));
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * n));
}

void Knn(benchmark::State& s) { timed(s, "Knn", [](std::size_t n) { return all_knn(view(n), KnnOptions{}); }); }
void ExactDups(benchmark::State& s) { timed(s, "ExactDups", [](std::size_t n) { return exact_duplicates(view(n)); }); }
void NearDups(benchmark::State& s) {
  (void)knn_of(static_cast<std::size_t>(s.range(0)));
  timed(s, "NearDups", [](std::size_t n) { return near_duplicates(view(n), knn_of(n)); });
}
void Outliers(benchmark::State& s) {
  (void)knn_of(static_cast<std::size_t>(s.range(0)));
  timed(s, "Outliers", [](std::size_t n) { return find_outliers(view(n), knn_of(n)); });
}
void OutliersNoVote(benchmark::State& s) {
  (void)knn_of(static_cast<std::size_t>(s.range(0)));
  OutlierOptions o;
  o.vote_fraction = 1;
  timed(s, "OutliersNoVote", [o](std::size_t n) { return find_outliers(view(n), knn_of(n), o); });
}
void CleanPoints(benchmark::State& s) {
  timed(s, "CleanPoints", [](std::size_t n) { return clean_points(view(n), KnnOptions{}, {}); });
}

BENCHMARK(Knn)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(ExactDups)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(NearDups)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(Outliers)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(OutliersNoVote)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(CleanPoints)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond)->UseRealTime();

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  for (const char* n : {"100000", "1000000"}) {
    const double knn = median(g_times[std::string("Knn/") + n]);
    if (knn <= 0) continue;
    std::printf("n = %s: kNN %.1f ms", n, 1e3 * knn);
    for (const char* name : {"ExactDups", "NearDups", "Outliers", "OutliersNoVote", "CleanPoints"}) {
      const double t = median(g_times[std::string(name) + "/" + n]);
      if (t > 0) std::printf(", %s %.1f ms = %.1f%% of kNN", name, 1e3 * t, 100.0 * t / knn);
    }
    std::printf("\n");
  }
  return 0;
}
