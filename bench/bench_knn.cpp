// Benchmark of the all-kNN methods (build + queries timed together, real time): knn_wspd vs
// nanoflann 1.4.3 with parallel queries in input order and with Morton-sorted points, on
// area-uniform samples of a torus (R = 1, r = 0.3) and a uniform cube; n = 1e5 and 1e6 (4e6 when
// LFSRECON_BENCH_LARGE=1), k = 8, 16, 32, plus single-thread runs (tbb::task_arena(1)).
// Counters: items_per_second (points per second), extra_B_per_pt = peak heap bytes of the call
// beyond the output arrays (n * k * 12 bytes), measured with a counting operator new.
// After the run a table prints, per configuration, the time ratio of each baseline to WSPD
// (median of repetitions when --benchmark_repetitions > 1) and the parallel speed-up.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <memory>
#include <new>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <tbb/task_arena.h>

#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/knn/knn_kdtree.hpp"
#include "lfsrecon/knn/knn_wspd.hpp"

// ---- heap accounting: every operator new carries a 16-byte size header --------------------------
namespace {
std::atomic<long long> g_current{0};
std::atomic<long long> g_peak{0};

void* counted_alloc(std::size_t size) {
  void* raw = std::malloc(size + 16);
  if (raw == nullptr) throw std::bad_alloc();
  std::memcpy(raw, &size, sizeof size);
  const long long now = g_current.fetch_add(static_cast<long long>(size), std::memory_order_relaxed) +
                        static_cast<long long>(size);
  long long peak = g_peak.load(std::memory_order_relaxed);
  while (now > peak && !g_peak.compare_exchange_weak(peak, now, std::memory_order_relaxed)) {
  }
  return static_cast<char*>(raw) + 16;
}

void counted_free(void* p) noexcept {
  if (p == nullptr) return;
  void* raw = static_cast<char*>(p) - 16;
  std::size_t size;
  std::memcpy(&size, raw, sizeof size);
  g_current.fetch_sub(static_cast<long long>(size), std::memory_order_relaxed);
  std::free(raw);
}
}  // namespace

void* operator new(std::size_t size) { return counted_alloc(size); }
void* operator new[](std::size_t size) { return counted_alloc(size); }
void operator delete(void* p) noexcept { counted_free(p); }
void operator delete[](void* p) noexcept { counted_free(p); }
void operator delete(void* p, std::size_t) noexcept { counted_free(p); }
void operator delete[](void* p, std::size_t) noexcept { counted_free(p); }

namespace {

using Cloud = std::vector<double>;

Cloud torus(std::size_t n, std::uint64_t seed) {
  const double R = 1.0, r = 0.3, two_pi = 2 * std::numbers::pi;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Cloud c;
  c.reserve(3 * n);
  while (c.size() < 3 * n) {
    const double a = two_pi * u(rng), b = two_pi * u(rng);
    if (u(rng) * (R + r) > R + r * std::cos(b)) continue;  // area element (R + r cos b)
    c.insert(c.end(), {(R + r * std::cos(b)) * std::cos(a), (R + r * std::cos(b)) * std::sin(a), r * std::sin(b)});
  }
  return c;
}

Cloud cube(std::size_t n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Cloud c(3 * n);
  for (double& x : c) x = u(rng);
  return c;
}

const Cloud& dataset(const std::string& shape, std::size_t n) {
  static std::map<std::pair<std::string, std::size_t>, std::unique_ptr<Cloud>> cache;
  auto& slot = cache[{shape, n}];
  if (!slot) slot = std::make_unique<Cloud>(shape == "torus" ? torus(n, 42) : cube(n, 43));
  return *slot;
}

enum class Method { wspd, kdtree_input, kdtree_morton };
const char* method_name(Method m) {
  return m == Method::wspd ? "wspd" : (m == Method::kdtree_input ? "nanoflann_input" : "nanoflann_morton");
}

lfsrecon::KnnResult run(Method m, const lfsrecon::PointView& v, std::size_t k) {
  if (m == Method::wspd) {
    lfsrecon::KnnWspdOptions o;
    o.k = k;
    return lfsrecon::knn_wspd(v, o);
  }
  lfsrecon::KnnKdtreeOptions o;
  o.k = k;
  o.morton_order = m == Method::kdtree_morton;
  return lfsrecon::knn_kdtree(v, o);
}

void bench(benchmark::State& state, std::string shape, std::size_t n, std::size_t k, Method m, int threads) {
  const Cloud& c = dataset(shape, n);
  const lfsrecon::PointView v(c.data(), n);
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  double extra = 0;
  for (auto _ : state) {
    const long long before = g_current.load();
    g_peak.store(before);
    arena.execute([&] {
      lfsrecon::KnnResult r = run(m, v, k);
      benchmark::DoNotOptimize(r.indices.data());
      benchmark::ClobberMemory();
    });
    const double output = static_cast<double>(n * k * (sizeof(lfsrecon::index_t) + sizeof(double)));
    extra = (static_cast<double>(g_peak.load() - before) - output) / static_cast<double>(n);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * static_cast<std::int64_t>(n));
  state.counters["extra_B_per_pt"] = extra;
  state.counters["threads"] = threads > 0 ? threads : tbb::this_task_arena::max_concurrency();
}

std::string config_name(const std::string& shape, std::size_t n, std::size_t k) {
  return "knn/" + shape + "/n:" + std::to_string(n) + "/k:" + std::to_string(k);
}

void register_all() {
  const bool large = std::getenv("LFSRECON_BENCH_LARGE") != nullptr;
  struct Config {
    std::string shape;
    std::size_t n, k;
    bool single_thread;
  };
  std::vector<Config> configs;
  for (std::size_t n : {std::size_t{100000}, std::size_t{1000000}})
    for (std::size_t k : {8u, 16u, 32u}) configs.push_back({"torus", n, k, k == 16});
  for (std::size_t n : {std::size_t{100000}, std::size_t{1000000}}) configs.push_back({"cube", n, 16, false});
  if (large) configs.push_back({"torus", 4000000, 16, false});
  for (const Config& cfg : configs) {
    for (Method m : {Method::wspd, Method::kdtree_input, Method::kdtree_morton}) {
      for (int threads : {0, 1}) {
        if (threads == 1 && !cfg.single_thread) continue;
        const std::string name = config_name(cfg.shape, cfg.n, cfg.k) + "/" + method_name(m) +
                                 (threads == 1 ? "/threads:1" : "/threads:all");
        benchmark::RegisterBenchmark(name.c_str(), bench, cfg.shape, cfg.n, cfg.k, m, threads)
            ->UseRealTime()
            ->Unit(benchmark::kMillisecond);
      }
    }
  }
}

// Console output plus a ratio table from the same run (medians when repeated).
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      const std::string name = r.run_name.function_name;
      if (r.run_type == Run::RT_Aggregate) {
        if (r.aggregate_name == "median") median_[name] = r.GetAdjustedRealTime();
      } else if (!r.error_occurred) {
        auto& s = single_[name];
        s.first += r.GetAdjustedRealTime(), s.second += 1;
      }
    }
    ConsoleReporter::ReportRuns(runs);
  }

  void Finalize() override {
    ConsoleReporter::Finalize();
    std::map<std::string, std::map<std::string, double>> by_config;  // config -> "method/threads" -> ms
    auto add = [&](const std::string& name, double t) {
      const std::size_t a = name.find("/wspd/") != std::string::npos ? name.find("/wspd/")
                                                                       : name.find("/nanoflann_");
      if (a == std::string::npos) return;
      by_config[name.substr(0, a)][name.substr(a + 1)] = t;
    };
    for (const auto& [name, s] : single_)
      if (!median_.count(name)) add(name, s.first / s.second);
    for (const auto& [name, t] : median_) add(name, t);
    std::printf("\n| configuration | WSPD ms | nanoflann input ms | nanoflann Morton ms | Morton/WSPD | input/WSPD |"
                " WSPD 1-thread ms | WSPD speed-up | Morton speed-up |\n|---|---|---|---|---|---|---|---|---|\n");
    for (const auto& [cfg, t] : by_config) {
      auto get = [&](const char* key) { return t.count(key) ? t.at(key) : std::nan(""); };
      const double w = get("wspd/threads:all"), in = get("nanoflann_input/threads:all"),
                   mo = get("nanoflann_morton/threads:all"), w1 = get("wspd/threads:1"),
                   mo1 = get("nanoflann_morton/threads:1");
      std::printf("| %s | %.1f | %.1f | %.1f | %.2f | %.2f | %.1f | %.2f | %.2f |\n", cfg.c_str(), w, in, mo, mo / w,
                  in / w, w1, w1 / w, mo1 / mo);
    }
    std::fflush(stdout);
  }

 private:
  std::map<std::string, double> median_;
  std::map<std::string, std::pair<double, int>> single_;
};

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  register_all();
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  return 0;
}
