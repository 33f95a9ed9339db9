// Step 3: maximal k-hop-stable subsample, sequential greedy reference and a parallel
// deterministic-reservation version with identical output. Contract in hop_stable_subsample.hpp.
#include "lfsrecon/subsample/hop_stable_subsample.hpp"

#include <algorithm>
#include <atomic>
#include <bit>
#include <numeric>
#include <string>

#include <tbb/blocked_range.h>
#include <tbb/combinable.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "lfsrecon/core/error.hpp"

namespace lfsrecon {
namespace detail {
namespace {

enum : unsigned char { kUndecided = 0, kIn = 1, kOut = 2 };

// After this many rounds the remaining vertices are finished by the greedy scan. Random priorities
// need far fewer rounds (see the benchmark); adversarial ones (priority = position along a path)
// would otherwise need n/(k+1) rounds of O(remaining) work each.
constexpr std::size_t kMaxParallelRounds = 48;

// Depth-bounded BFS with a visited stamp array reused across searches: no allocation per search
// once the queue has grown to the largest ball.
struct BallSearch {
  std::vector<std::uint32_t> stamp;
  std::vector<index_t> queue;
  std::uint32_t epoch = 0;

  // Calls f(u) for every u != source within `hops` hops, nearest levels first; stops early and
  // returns false as soon as f returns false.
  template <typename F>
  bool visit(const CsrGraph& g, index_t source, unsigned hops, F&& f) {
    if (stamp.size() != g.vertex_count()) {
      stamp.assign(g.vertex_count(), 0);
      epoch = 0;
    }
    if (++epoch == 0) {  // wrapped: old stamps could alias the new epoch
      std::fill(stamp.begin(), stamp.end(), 0);
      epoch = 1;
    }
    queue.clear();
    queue.push_back(source);
    stamp[source] = epoch;
    std::size_t head = 0;
    for (unsigned depth = 0; depth < hops && head < queue.size(); ++depth) {
      const std::size_t level_end = queue.size();
      for (; head < level_end; ++head) {
        for (const index_t u : g.neighbours_of(queue[head])) {
          if (stamp[u] == epoch) continue;
          stamp[u] = epoch;
          if (!f(u)) return false;
          queue.push_back(u);
        }
      }
    }
    return true;
  }
};

// The caller's priorities are used in place; the default ones are generated into `storage`.
std::span<const std::uint64_t> resolve_priorities(std::size_t n, const HopStableOptions& options,
                                                  std::vector<std::uint64_t>& storage) {
  if (!options.priorities.empty()) {
    if (options.priorities.size() != n) {
      throw Error(ErrorCode::invalid_argument, "hop_stable_subsample: " + std::to_string(options.priorities.size()) +
                                                   " priorities for " + std::to_string(n) + " vertices");
    }
    return options.priorities;
  }
  std::vector<std::uint64_t>& p = storage;
  p.resize(n);
  const std::uint64_t base = splitmix64(options.seed);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) p[i] = splitmix64(base + i);
  });
  return p;
}

// Greedy scan over `order` (ascending priority), starting from a consistent partial state.
void greedy_scan(const CsrGraph& g, std::span<const index_t> order, unsigned hops, std::vector<unsigned char>& status,
                 BallSearch& bfs, std::size_t& searches) {
  for (const index_t v : order) {
    if (status[v] != kUndecided) continue;
    status[v] = kIn;
    ++searches;
    bfs.visit(g, v, hops, [&](index_t u) {
      status[u] = kOut;
      return true;
    });
  }
}

SubsampleResult finish(const CsrGraph& g, const std::vector<unsigned char>& status, SubsampleDiagnostics diag) {
  SubsampleResult res;
  const std::size_t n = g.vertex_count();
  res.is_site.assign(n, 0);
  for (std::size_t v = 0; v < n; ++v) {
    if (status[v] == kIn) {
      res.is_site[v] = 1;
      res.sites.push_back(static_cast<index_t>(v));
      if (g.degree(v) == 0) ++diag.isolated_sites;
    }
  }
  diag.sites = res.sites.size();
  res.diagnostics = diag;
  return res;
}

void sort_by_priority(std::vector<index_t>& order, std::span<const std::uint64_t> prio) {
  std::sort(order.begin(), order.end(), [&](index_t a, index_t b) { return prio[a] != prio[b] ? prio[a] < prio[b] : a < b; });
}

}  // namespace
}  // namespace detail

std::vector<std::uint64_t> coordinate_priorities(const PointView& points, std::uint64_t seed) {
  const std::size_t n = points.size();
  std::vector<std::uint64_t> p(n);
  const std::uint64_t base = splitmix64(seed ^ 0x6C66737265636F6EULL);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      std::uint64_t h = base;
      for (int d = 0; d < 3; ++d) {
        const double x = points.coord(i, d);
        h = splitmix64(h ^ std::bit_cast<std::uint64_t>(x == 0.0 ? 0.0 : x));
      }
      p[i] = h;
    }
  });
  return p;
}

SubsampleResult hop_stable_subsample_sequential(const CsrGraph& graph, const HopStableOptions& options) {
  using namespace detail;
  const std::size_t n = graph.vertex_count();
  std::vector<std::uint64_t> storage;
  const std::span<const std::uint64_t> prio = resolve_priorities(n, options, storage);
  std::vector<index_t> order(n);
  std::iota(order.begin(), order.end(), index_t{0});
  sort_by_priority(order, prio);
  std::vector<unsigned char> status(n, kUndecided);
  BallSearch bfs;
  SubsampleDiagnostics diag;
  greedy_scan(graph, order, options.hops, status, bfs, diag.ball_searches);
  return finish(graph, status, diag);
}

SubsampleResult hop_stable_subsample(const CsrGraph& graph, const HopStableOptions& options) {
  using namespace detail;
  const std::size_t n = graph.vertex_count();
  std::vector<std::uint64_t> storage;
  const std::span<const std::uint64_t> prio = resolve_priorities(n, options, storage);
  const unsigned hops = options.hops;
  auto higher = [&](index_t u, index_t v) { return prio[u] != prio[v] ? prio[u] < prio[v] : u < v; };

  std::vector<unsigned char> status(n, kUndecided);
  std::vector<unsigned char> joins(n, 0);
  std::vector<index_t> blocker(n, invalid_index);  // last undecided higher-priority ball member seen
  std::vector<index_t> pending(n);
  std::iota(pending.begin(), pending.end(), index_t{0});
  std::vector<index_t> joiners;
  tbb::enumerable_thread_specific<BallSearch> bfs_ets;
  tbb::combinable<std::size_t> searches([] { return std::size_t{0}; });
  SubsampleDiagnostics diag;

  while (!pending.empty() && diag.rounds < kMaxParallelRounds) {
    ++diag.rounds;
    // Phase A: decide from the state frozen at the start of the round (status is not written here).
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pending.size(), 512), [&](const tbb::blocked_range<std::size_t>& r) {
      auto& bfs = bfs_ets.local();
      std::size_t& local_searches = searches.local();
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        const index_t v = pending[i];
        if (blocker[v] != invalid_index && status[blocker[v]] == kUndecided) continue;  // still waits
        ++local_searches;
        const bool free = bfs.visit(graph, v, hops, [&](index_t u) {
          if (status[u] == kUndecided && higher(u, v)) {
            blocker[v] = u;
            return false;
          }
          return true;
        });
        if (free) joins[v] = 1;
      }
    });
    // Phase B: joiners (pairwise > k hops apart, since each saw no undecided higher one) exclude
    // their balls. Several threads may store kOut into the same byte: relaxed atomic stores.
    joiners.clear();
    for (const index_t v : pending) {
      if (joins[v] != 0) joiners.push_back(v);
    }
    for (const index_t v : joiners) status[v] = kIn;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, joiners.size(), 64), [&](const tbb::blocked_range<std::size_t>& r) {
      auto& bfs = bfs_ets.local();
      std::size_t& local_searches = searches.local();
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        ++local_searches;
        bfs.visit(graph, joiners[i], hops, [&](index_t u) {
          std::atomic_ref<unsigned char>(status[u]).store(kOut, std::memory_order_relaxed);
          return true;
        });
      }
    });
    // Phase C: keep the undecided, in their current (deterministic) order.
    std::size_t kept = 0;
    for (const index_t v : pending) {
      if (status[v] == kUndecided) pending[kept++] = v;
    }
    pending.resize(kept);
  }
  diag.ball_searches = searches.combine([](std::size_t a, std::size_t b) { return a + b; });
  if (!pending.empty()) {
    // Every decided vertex is final and every undecided one has no chosen vertex within k hops,
    // which is exactly the greedy scan's state before it reaches them.
    sort_by_priority(pending, prio);
    BallSearch bfs;
    greedy_scan(graph, pending, hops, status, bfs, diag.ball_searches);
  }
  return finish(graph, status, diag);
}

}  // namespace lfsrecon
