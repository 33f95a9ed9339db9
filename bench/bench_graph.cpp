// Benchmarks for steps 2-4 (neighbourhood graph, k-hop-stable subsample, graph Voronoi diagram).
// Each benchmark times the library's parallel stage and, in the same run, its baseline, and reports
// the ratio baseline / library. Threads: a task_arena of 1 or 2.
//  * BM_NeighbourhoodGraphTorus: the pipeline's real input, a blue-noise torus sample (R = 1,
//    r = 0.3) with the library's kNN (k = 16) and phi (estimate_lfs); baseline = the previous
//    implementation (kNN rows where they reach, a nanoflann kd-tree for the other balls, atomic
//    transpose), kept below verbatim as baseline::tree_graph; both graphs are compared once.
//  * BM_NeighbourhoodGraph: a jittered planar lattice (spacing 1, jitter +-0.35, phi = 0.75, c = 2.5,
//    kNN rows k = 16 from nanoflann): the same baseline, plus the library without kNN rows.
//  * BM_HopStableSubsample, BM_GraphVoronoi (lattice, k_hop = 3): baseline = the sequential reference.
// Args: {n, threads}. Run: bench_graph --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include <nanoflann.hpp>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/graph/neighbourhood_graph.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/lfs/estimate_lfs.hpp"
#include "lfsrecon/sample/surface_sample.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"
#include "lfsrecon/voronoi/graph_voronoi.hpp"

// The previous neighbourhood_graph (before the Morton-grid rewrite), as the baseline.
namespace baseline {
using namespace lfsrecon;
namespace {

// Points per output block: big enough to amortise one buffer per block, small enough to balance.
constexpr std::size_t kBlock = 1024;
// Up to this many balls that the kNN rows cannot answer are linear scans instead of a kd-tree build
// (a scan of 1e6 points costs about 1% of building the tree over them).
constexpr std::size_t kMaxScanQueries = 16;

inline double dist2(const double* xyz, std::size_t a, std::size_t b) noexcept {
  const double dx = xyz[3 * a] - xyz[3 * b];
  const double dy = xyz[3 * a + 1] - xyz[3 * b + 1];
  const double dz = xyz[3 * a + 2] - xyz[3 * b + 2];
  return dx * dx + dy * dy + dz * dz;
}

struct XyzAdaptor {
  const double* xyz;
  std::size_t n;
  [[nodiscard]] std::size_t kdtree_get_point_count() const { return n; }
  [[nodiscard]] double kdtree_get_pt(std::size_t i, std::size_t d) const { return xyz[3 * i + d]; }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};

using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, XyzAdaptor>, XyzAdaptor, 3, index_t>;

// nanoflann result sink: the tree searches with an inflated radius (its own test is `dist < r` and
// its pruning bounds are rounded), and each candidate is re-decided with the one exact formula.
struct BallCollector {
  using DistanceType = double;
  using IndexType = index_t;
  const double* xyz;
  const unsigned char* valid;
  std::vector<index_t>* out;
  std::size_t self;
  double r2_exact;
  double r2_search;

  void init() {}
  void clear() {}
  [[nodiscard]] std::size_t size() const { return out->size(); }
  [[nodiscard]] bool full() const { return true; }
  [[nodiscard]] double worstDist() const { return r2_search; }
  bool addPoint(double, index_t idx) {
    if (idx != self && valid[idx] != 0 && dist2(xyz, self, idx) <= r2_exact) out->push_back(idx);
    return true;
  }
};

// Exclusive prefix sum of counts into offsets (n + 1).
std::vector<std::uint64_t> prefix_offsets(const std::vector<std::uint32_t>& counts) {
  std::vector<std::uint64_t> off(counts.size() + 1);
  off[0] = 0;
  for (std::size_t i = 0; i < counts.size(); ++i) off[i + 1] = off[i] + counts[i];
  return off;
}

bool row_contains(std::span<const index_t> row, index_t v) { return std::find(row.begin(), row.end(), v) != row.end(); }

}  // namespace

NeighbourhoodGraph tree_graph(const PointView& points, std::span<const double> phi, const KnnResult* knn,
                                       const NeighbourhoodGraphOptions& options) {
  const std::size_t n = points.size();
  if (phi.size() != n) {
    throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: phi has " + std::to_string(phi.size()) +
                                                 " values for " + std::to_string(n) + " points");
  }
  if (!(options.c > 0.0) || !std::isfinite(options.c)) {
    throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: option c must be a positive finite number");
  }
  if (n >= static_cast<std::size_t>(invalid_index)) {
    throw Error(ErrorCode::resource, "neighbourhood_graph: more points than index_t can address");
  }
  if (knn != nullptr && knn->k == 0) knn = nullptr;
  if (knn != nullptr && knn->size() != n) {
    throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: knn has " + std::to_string(knn->size()) +
                                                 " rows for " + std::to_string(n) + " points");
  }
  if (options.rule == EdgeRule::mutual && knn == nullptr) {
    throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: rule mutual needs the kNN lists");
  }

  NeighbourhoodGraph result;
  auto& diag = result.diagnostics;
  CsrGraph& g = result.graph;
  if (n == 0) {
    g.offsets.assign(1, 0);
    return result;
  }

  // Packed double input is read in place; anything else is widened once into a packed copy.
  std::vector<double> xyz_copy;
  const double* xyz = nullptr;
  if (points.scalar_type() == ScalarType::f64 && points.stride_bytes() == 3 * sizeof(double)) {
    xyz = static_cast<const double*>(points.data());
  } else {
    xyz_copy.resize(3 * n);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        for (int d = 0; d < 3; ++d) xyz_copy[3 * i + d] = points.coord(i, d);
      }
    });
    xyz = xyz_copy.data();
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(xyz[3 * i]) || !std::isfinite(xyz[3 * i + 1]) || !std::isfinite(xyz[3 * i + 2])) {
      throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: point " + std::to_string(i) + " has a non-finite coordinate");
    }
    if (phi[i] < 0.0) {
      throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: phi[" + std::to_string(i) + "] is negative");
    }
  }
  if (knn != nullptr) {
    for (std::size_t e = 0; e < knn->indices.size(); ++e) {
      const index_t j = knn->indices[e];
      if (j != invalid_index && j >= n) {
        throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: knn row " + std::to_string(e / knn->k) +
                                                     " names point " + std::to_string(j) + " >= n");
      }
    }
  }

  // Per point: squared radius and how its ball is answered. A kNN row holds the whole ball when its
  // last entry lies strictly outside (every point not in the row is at least that far) or when the
  // row is padded (it holds all other points).
  enum : unsigned char { kDegenerate = 0, kTree = 1, kRow = 2 };
  std::vector<double> r2(n);
  std::vector<unsigned char> how(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const double radius = options.c * phi[i];
      r2[i] = radius * radius;
      if (!std::isfinite(phi[i]) || !std::isfinite(radius)) {
        how[i] = kDegenerate;
      } else if (knn != nullptr) {
        const index_t last = knn->neighbours(i)[knn->k - 1];
        how[i] = (last == invalid_index || dist2(xyz, i, last) > r2[i]) ? kRow : kTree;
      } else {
        how[i] = kTree;
      }
    }
  });
  for (std::size_t i = 0; i < n; ++i) {
    diag.degenerate += how[i] == kDegenerate ? 1 : 0;
    diag.queries_from_knn += how[i] == kRow ? 1 : 0;
    diag.queries_from_tree += how[i] == kTree ? 1 : 0;
  }

  // Out rows: t in out(s) iff t != s, t not degenerate, d2 <= r2(s), and the rule's symmetric extra
  // conditions (min: d2 <= r2(t); mutual: each in the other's kNN row). Symmetric conditions mean
  // that t in out(s) and d2 <= r2(t) imply s in out(t); what the transpose can add is only the
  // pairs with r2(s) < d2 <= r2(t) (handled below).
  const EdgeRule rule = options.rule;
  auto accept = [&](std::size_t s, index_t t, double d2) {
    if (t == s || how[t] == kDegenerate || !(d2 <= r2[s])) return false;
    if (rule == EdgeRule::min) return d2 <= r2[t];
    if (rule == EdgeRule::mutual) {
      return row_contains(knn->neighbours(s), t) && row_contains(knn->neighbours(t), static_cast<index_t>(s));
    }
    return true;
  };
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<std::uint32_t> count(n, 0);
  // Pass 1a counts the kNN-row balls (cheap to redo in pass 2).
  auto count_rows = [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        if (how[s] != kRow) continue;
        std::uint32_t c = 0;
        for (const index_t t : knn->neighbours(s)) {
          if (t == invalid_index) break;
          c += accept(s, t, dist2(xyz, s, t)) ? 1 : 0;
        }
        count[s] = c;
      }
    });
  };
  // The tree is built only when worth it: a handful of balls are cheaper as linear scans than a
  // sequential O(n log n) build; otherwise the build overlaps pass 1a.
  XyzAdaptor adaptor{xyz, n};
  std::unique_ptr<KdTree> tree;
  const bool scan = diag.queries_from_tree <= kMaxScanQueries;
  if (!scan) {
    tbb::parallel_invoke(
        [&] { tree = std::make_unique<KdTree>(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(16)); }, count_rows);
  } else {
    count_rows();
  }
  // Pass 1b: the other balls, answers kept per block (in vertex order) for pass 2.
  std::vector<std::vector<index_t>> tree_rows(blocks);
  tbb::enumerable_thread_specific<std::vector<index_t>> scratch_ets;
  if (diag.queries_from_tree > 0) {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks, 1), [&](const tbb::blocked_range<std::size_t>& br) {
      auto& cand = scratch_ets.local();
      for (std::size_t b = br.begin(); b != br.end(); ++b) {
        const std::size_t end = std::min(n, (b + 1) * kBlock);
        for (std::size_t s = b * kBlock; s < end; ++s) {
          if (how[s] != kTree) continue;
          cand.clear();
          if (scan) {
            for (std::size_t t = 0; t < n; ++t) {
              if (dist2(xyz, s, t) <= r2[s]) cand.push_back(static_cast<index_t>(t));
            }
          } else {
            // The relative inflation covers nanoflann's rounded pruning bounds; the additive term
            // lets a zero radius still report exact duplicates (nanoflann keeps only dist < radius).
            BallCollector sink{xyz, how.data(), &cand, s, r2[s], r2[s] * (1.0 + 1e-9) + 1e-300};
            tree->findNeighbors(sink, &xyz[3 * s], nanoflann::SearchParams(32, 0.0F, false));
            std::sort(cand.begin(), cand.end());
          }
          std::uint32_t c = 0;
          for (const index_t t : cand) {
            if (accept(s, t, dist2(xyz, s, t))) {
              tree_rows[b].push_back(t);
              ++c;
            }
          }
          count[s] = c;
        }
      }
    });
  }
  std::vector<std::uint64_t> off = prefix_offsets(count);
  std::vector<index_t> nbr(off[n]);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks, 1), [&](const tbb::blocked_range<std::size_t>& br) {
    for (std::size_t b = br.begin(); b != br.end(); ++b) {
      const std::size_t end = std::min(n, (b + 1) * kBlock);
      std::size_t taken = 0;
      for (std::size_t s = b * kBlock; s < end; ++s) {
        index_t* dst = nbr.data() + off[s];
        if (how[s] == kRow) {
          index_t* p = dst;
          for (const index_t t : knn->neighbours(s)) {
            if (t == invalid_index) break;
            if (accept(s, t, dist2(xyz, s, t))) *p++ = t;
          }
          std::sort(dst, p);
        } else if (how[s] == kTree) {
          std::copy_n(tree_rows[b].begin() + static_cast<std::ptrdiff_t>(taken), count[s], dst);
          taken += count[s];
        }
      }
      std::vector<index_t>().swap(tree_rows[b]);
    }
  });

  // Transpose completion: s in out(t) with d2 > r2(s) means the edge is missing from out(s).
  // Counted with atomic increments (totals are order-free), placed by atomic cursors, then each
  // row sorted: the result does not depend on the schedule. Constant phi gives no such pairs.
  std::vector<std::uint32_t> extra(n, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t t = r.begin(); t != r.end(); ++t) {
      for (std::uint64_t e = off[t]; e < off[t + 1]; ++e) {
        const index_t s = nbr[e];
        if (!(dist2(xyz, s, t) <= r2[s])) std::atomic_ref<std::uint32_t>(extra[s]).fetch_add(1, std::memory_order_relaxed);
      }
    }
  });
  std::uint64_t extra_total = 0;
  for (std::size_t s = 0; s < n; ++s) extra_total += extra[s];
  if (extra_total == 0) {
    g.offsets = std::move(off);
    g.neighbours = std::move(nbr);
  } else {
    const std::vector<std::uint64_t> xoff = prefix_offsets(extra);
    std::vector<index_t> xnbr(xoff[n]);
    std::fill(extra.begin(), extra.end(), 0);  // reused as fill cursors
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t t = r.begin(); t != r.end(); ++t) {
        for (std::uint64_t e = off[t]; e < off[t + 1]; ++e) {
          const index_t s = nbr[e];
          if (!(dist2(xyz, s, t) <= r2[s])) {
            const std::uint32_t pos = std::atomic_ref<std::uint32_t>(extra[s]).fetch_add(1, std::memory_order_relaxed);
            xnbr[xoff[s] + pos] = static_cast<index_t>(t);
          }
        }
      }
    });
    std::vector<std::uint32_t>& deg = count;  // reused: out(s) and extra(s) are disjoint
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        std::sort(xnbr.begin() + static_cast<std::ptrdiff_t>(xoff[s]), xnbr.begin() + static_cast<std::ptrdiff_t>(xoff[s + 1]));
        deg[s] = static_cast<std::uint32_t>((off[s + 1] - off[s]) + (xoff[s + 1] - xoff[s]));
      }
    });
    g.offsets = prefix_offsets(deg);
    g.neighbours.resize(g.offsets[n]);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        std::merge(nbr.begin() + static_cast<std::ptrdiff_t>(off[s]), nbr.begin() + static_cast<std::ptrdiff_t>(off[s + 1]),
                   xnbr.begin() + static_cast<std::ptrdiff_t>(xoff[s]), xnbr.begin() + static_cast<std::ptrdiff_t>(xoff[s + 1]),
                   g.neighbours.begin() + static_cast<std::ptrdiff_t>(g.offsets[s]));
      }
    });
  }

  diag.edges = g.edge_count();
  diag.mean_degree = static_cast<double>(g.neighbours.size()) / static_cast<double>(n);
  for (std::size_t s = 0; s < n; ++s) {
    const std::size_t d = g.degree(s);
    diag.max_degree = std::max(diag.max_degree, d);
    if (d == 0) ++diag.isolated;
  }
  return result;
}

}  // namespace baseline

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


struct TorusData {
  SurfaceSample sample;
  KnnResult knn;
  std::vector<double> phi;
};

// Blue-noise torus with the pipeline's kNN and phi (as reconstruct() prepares them for the graph).
const TorusData& torus(std::size_t n) {
  static std::map<std::size_t, std::unique_ptr<TorusData>> cache;
  auto& slot = cache[n];
  if (slot) return *slot;
  slot = std::make_unique<TorusData>();
  SampleOptions o;
  o.n = n;
  o.sampling = Sampling::blue;
  o.seed = 7;
  o.compute_sampling_radius = false;
  slot->sample = sample_surface(ShapeParams{Shape::torus, 0, 0, 0}, o);
  const PointView pv = slot->sample.cloud.view();
  slot->knn = all_knn(pv, KnnOptions{});
  slot->phi = estimate_lfs(pv, slot->knn, {}).phi;
  for (double& p : slot->phi) {
    if (!std::isfinite(p)) p = 0.0;
  }
  return *slot;
}

void BM_NeighbourhoodGraphTorus(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  const TorusData& d = torus(n);
  const PointView pv = d.sample.cloud.view();
  double main_s = 0.0, base_s = 0.0;
  NeighbourhoodGraphDiagnostics diag;
  bool checked = false;
  for (auto _ : state) {
    auto t0 = Clock::now();
    auto g = run_with_threads(threads, [&] { return neighbourhood_graph(pv, d.phi, &d.knn); });
    const double t = seconds_since(t0);
    state.SetIterationTime(t);
    main_s += t;
    diag = g.diagnostics;
    t0 = Clock::now();
    auto o = run_with_threads(threads, [&] { return baseline::tree_graph(pv, d.phi, &d.knn, {}); });
    base_s += seconds_since(t0);
    if (!checked && (o.graph.offsets != g.graph.offsets || o.graph.neighbours != g.graph.neighbours)) {
      state.SkipWithError("graph differs from the baseline's");
    }
    checked = true;
  }
  const auto it = static_cast<double>(state.iterations());
  state.counters["old_ms"] = 1e3 * base_s / it;
  state.counters["ratio_old_vs_new"] = base_s / main_s;
  state.counters["mean_degree"] = diag.mean_degree;
  state.counters["from_knn"] = static_cast<double>(diag.queries_from_knn);
  state.counters["from_grid"] = static_cast<double>(diag.queries_from_tree);
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(n));
}

void BM_NeighbourhoodGraph(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  const Data& d = data(n);
  const PointView pv(d.xyz.data(), n);
  double main_s = 0.0, base_s = 0.0, tree_s = 0.0;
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
    tree_s += seconds_since(t0);
    benchmark::DoNotOptimize(b.graph.neighbours.data());
    t0 = Clock::now();
    auto o = run_with_threads(threads, [&] { return baseline::tree_graph(pv, d.phi, &d.knn, {}); });
    base_s += seconds_since(t0);
    benchmark::DoNotOptimize(o.graph.neighbours.data());
    if (o.graph.neighbours != g.graph.neighbours) state.SkipWithError("graph differs from the baseline's");
  }
  const auto it = static_cast<double>(state.iterations());
  state.counters["no_knn_ms"] = 1e3 * tree_s / it;
  state.counters["old_ms"] = 1e3 * base_s / it;
  state.counters["ratio_old_vs_new"] = base_s / main_s;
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

BENCHMARK(BM_NeighbourhoodGraphTorus)->Apply(sizes);
BENCHMARK(BM_NeighbourhoodGraph)->Apply(sizes);
BENCHMARK(BM_HopStableSubsample)->Apply(sizes);
BENCHMARK(BM_GraphVoronoi)->Apply(sizes);

}  // namespace

BENCHMARK_MAIN();
