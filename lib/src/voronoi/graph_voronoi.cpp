// Step 4: graph Voronoi diagram by multi-source BFS with a parent-restricted tie rule. Contract in
// graph_voronoi.hpp.
#include "lfsrecon/voronoi/graph_voronoi.hpp"

#include <algorithm>
#include <atomic>
#include <string>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "lfsrecon/core/error.hpp"

namespace lfsrecon {
namespace detail {
namespace {

// Everything both versions need: validated inputs, coordinates and the "is site a better owner
// for v than site b" comparison.
struct VoronoiSetup {
  const CsrGraph& g;
  std::vector<index_t> sites;  // sorted, unique
  std::vector<double> xyz_copy;  // widened coordinates when the input is not packed doubles
  const double* xyz = nullptr;   // 3n, or null (no Euclidean criterion)
  std::span<const std::uint64_t> prio;

  VoronoiSetup(const CsrGraph& graph, std::span<const index_t> raw_sites, const PointView& points,
               const GraphVoronoiOptions& options)
      : g(graph), sites(raw_sites.begin(), raw_sites.end()), prio(options.priorities) {
    const std::size_t n = g.vertex_count();
    for (std::size_t i = 0; i < sites.size(); ++i) {
      if (sites[i] >= n) {
        throw Error(ErrorCode::invalid_argument, "graph_voronoi: site " + std::to_string(i) + " is vertex " +
                                                     std::to_string(sites[i]) + ", the graph has " + std::to_string(n));
      }
    }
    std::sort(sites.begin(), sites.end());
    sites.erase(std::unique(sites.begin(), sites.end()), sites.end());
    if (!points.empty()) {
      if (points.size() != n) {
        throw Error(ErrorCode::invalid_argument, "graph_voronoi: " + std::to_string(points.size()) + " points for " +
                                                     std::to_string(n) + " vertices");
      }
      if (points.scalar_type() == ScalarType::f64 && points.stride_bytes() == 3 * sizeof(double)) {
        xyz = static_cast<const double*>(points.data());
      } else {
        xyz_copy.resize(3 * n);
        for (std::size_t i = 0; i < n; ++i) {
          for (int d = 0; d < 3; ++d) xyz_copy[3 * i + d] = points.coord(i, d);
        }
        xyz = xyz_copy.data();
      }
    }
    if (!prio.empty() && prio.size() != n) {
      throw Error(ErrorCode::invalid_argument, "graph_voronoi: " + std::to_string(prio.size()) + " priorities for " +
                                                   std::to_string(n) + " vertices");
    }
  }

  VoronoiSetup(const VoronoiSetup&) = delete;  // xyz may point into xyz_copy
  VoronoiSetup& operator=(const VoronoiSetup&) = delete;

  [[nodiscard]] double dist2(index_t a, index_t b) const noexcept {
    if (xyz == nullptr) return 0.0;
    const double dx = xyz[3 * a] - xyz[3 * b];
    const double dy = xyz[3 * a + 1] - xyz[3 * b + 1];
    const double dz = xyz[3 * a + 2] - xyz[3 * b + 2];
    return dx * dx + dy * dy + dz * dz;
  }

  // Best owner among v's parents (neighbours at hop h - 1); owners of parents are final.
  [[nodiscard]] index_t pull_owner(index_t v, std::uint32_t h, const std::uint32_t* hop, const index_t* owner) const {
    index_t best = invalid_index;
    double best_d2 = 0.0;
    for (const index_t u : g.neighbours_of(v)) {
      if (hop[u] != h - 1) continue;
      const index_t s = owner[u];
      if (s == best) continue;
      const double d2 = dist2(s, v);
      bool better = best == invalid_index || d2 < best_d2;
      if (!better && d2 == best_d2) {
        const std::uint64_t ps = prio.empty() ? 0 : prio[s];
        const std::uint64_t pb = prio.empty() ? 0 : prio[best];
        better = ps != pb ? ps < pb : s < best;
      }
      if (better) {
        best = s;
        best_d2 = d2;
      }
    }
    return best;
  }
};

void fill_diagnostics(GraphVoronoi& out, std::size_t site_count) {
  auto& d = out.diagnostics;
  d.sites = site_count;
  std::vector<std::uint32_t> region(out.owner.size(), 0);
  for (std::size_t v = 0; v < out.owner.size(); ++v) {
    if (out.owner[v] == invalid_index) {
      ++d.unreachable;
      continue;
    }
    d.max_hop = std::max(d.max_hop, out.hop[v]);
    d.max_region_size = std::max<std::size_t>(d.max_region_size, ++region[out.owner[v]]);
  }
}

}  // namespace
}  // namespace detail

GraphVoronoi graph_voronoi_sequential(const CsrGraph& graph, std::span<const index_t> sites, const PointView& points,
                                      const GraphVoronoiOptions& options) {
  const detail::VoronoiSetup setup(graph, sites, points, options);
  const std::size_t n = graph.vertex_count();
  GraphVoronoi out;
  out.owner.assign(n, invalid_index);
  out.hop.assign(n, invalid_hop);
  std::vector<index_t> queue;
  queue.reserve(n);
  for (const index_t s : setup.sites) {
    out.hop[s] = 0;
    out.owner[s] = s;
    queue.push_back(s);
  }
  // The queue is in level order, so every vertex's parents are settled before it is.
  for (std::size_t head = 0; head < queue.size(); ++head) {
    const index_t v = queue[head];
    if (out.hop[v] > 0) out.owner[v] = setup.pull_owner(v, out.hop[v], out.hop.data(), out.owner.data());
    for (const index_t u : graph.neighbours_of(v)) {
      if (out.hop[u] != invalid_hop) continue;
      out.hop[u] = out.hop[v] + 1;
      queue.push_back(u);
    }
  }
  detail::fill_diagnostics(out, setup.sites.size());
  return out;
}

GraphVoronoi graph_voronoi(const CsrGraph& graph, std::span<const index_t> sites, const PointView& points,
                           const GraphVoronoiOptions& options) {
  const detail::VoronoiSetup setup(graph, sites, points, options);
  const std::size_t n = graph.vertex_count();
  GraphVoronoi out;
  out.owner.assign(n, invalid_index);
  out.hop.assign(n, invalid_hop);
  std::vector<index_t> frontier(setup.sites);
  for (const index_t s : frontier) {
    out.hop[s] = 0;
    out.owner[s] = s;
  }
  tbb::enumerable_thread_specific<std::vector<index_t>> next_ets;
  std::vector<index_t> next;
  for (std::uint32_t h = 1; !frontier.empty(); ++h) {
    // Discovery: whichever thread wins the CAS only appends the vertex; the level is all it records.
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, frontier.size(), 256), [&](const tbb::blocked_range<std::size_t>& r) {
      auto& local = next_ets.local();
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        for (const index_t u : graph.neighbours_of(frontier[i])) {
          std::atomic_ref<std::uint32_t> hu(out.hop[u]);
          std::uint32_t expected = invalid_hop;
          if (hu.load(std::memory_order_relaxed) == invalid_hop &&
              hu.compare_exchange_strong(expected, h, std::memory_order_relaxed)) {
            local.push_back(u);
          }
        }
      }
    });
    next.clear();
    for (auto& local : next_ets) {
      next.insert(next.end(), local.begin(), local.end());
      local.clear();
    }
    // Pull: hop is not written in this phase and parents' owners are final.
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, next.size(), 256), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        const index_t v = next[i];
        out.owner[v] = setup.pull_owner(v, h, out.hop.data(), out.owner.data());
      }
    });
    frontier.swap(next);
  }
  detail::fill_diagnostics(out, setup.sites.size());
  return out;
}

}  // namespace lfsrecon
