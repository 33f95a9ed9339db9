// Step 4 of Algorithm 1: the graph Voronoi diagram of the samples with respect to the sites S_sub:
// hop[v] = hop distance from v to the nearest site, owner[v] = the site v is assigned to.
//
// Tie rule (total, schedule-free): a vertex at hop h takes the best owner among its "parents", the
// neighbours at hop h - 1, where better means smaller (squared Euclidean distance from the site to v,
// site priority, site index). Taking the owner from a parent rather than the globally best of all
// sites at hop h is what makes every region connected (v is joined to its site through a parent of
// the same region) and keeps hop[v] the true distance to owner[v]. Euclidean distance first gives
// rounder regions than an index rule; priorities (e.g. coordinate_priorities()) make the remaining
// exact ties independent of input order; without priorities the site index decides.
//
// graph_voronoi(): level-synchronous multi-source BFS, parallel over each frontier: discovery by a
// compare-and-swap on hop (which thread wins does not matter: only the level is recorded), then each
// new vertex pulls its owner from its parents. graph_voronoi_sequential(): the same rule with one
// queue; the two agree exactly. Vertices without a site in their component get owner invalid_index
// and hop invalid_hop.
// Complexity O(n + |E|) work, one parallel step per level; memory O(n).
// Thread-safety: reentrant; runs in the caller's task arena.
#pragma once
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/graph/csr_graph.hpp"

namespace lfsrecon {

inline constexpr std::uint32_t invalid_hop = std::numeric_limits<std::uint32_t>::max();

struct GraphVoronoiOptions {
  /// Optional per-vertex priorities (size n), used for the sites only: smaller wins a tie.
  std::span<const std::uint64_t> priorities = {};
};

struct GraphVoronoiDiagnostics {
  std::size_t sites = 0;            ///< distinct sites
  std::uint32_t max_hop = 0;        ///< largest finite hop (= BFS levels)
  std::size_t unreachable = 0;      ///< vertices with no site in their component
  std::size_t max_region_size = 0;  ///< vertices of the largest region (its site included)
};

struct GraphVoronoi {
  std::vector<index_t> owner;        ///< n: the owning site, or invalid_index
  std::vector<std::uint32_t> hop;    ///< n: hops to the owner, or invalid_hop
  GraphVoronoiDiagnostics diagnostics;
};

/// `points` gives the coordinates for the Euclidean tie-break (size n), or is empty to skip that
/// criterion. Throws Error(invalid_argument) when a site is >= n, or points / priorities have a
/// size other than n (and are not empty). Duplicate sites are merged.
GraphVoronoi graph_voronoi(const CsrGraph& graph, std::span<const index_t> sites, const PointView& points,
                           const GraphVoronoiOptions& options = {});

/// Sequential reference with the same rule and result.
GraphVoronoi graph_voronoi_sequential(const CsrGraph& graph, std::span<const index_t> sites, const PointView& points,
                                      const GraphVoronoiOptions& options = {});

}  // namespace lfsrecon
