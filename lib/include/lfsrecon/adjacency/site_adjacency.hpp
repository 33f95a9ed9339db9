// Step 5 of Algorithm 1: adjacencies between the sites S_sub read off the graph Voronoi diagram.
// Two sites a != b are *witnessed* by every graph edge (u, v) with owner(u) = a, owner(v) = b; the
// pair is *certified* when it has at least w_min witness edges.
//
// Why the rule is this permissive [proposal, deviates from pipeline.md §2.5 (ii)]: in our pipeline
// the certified graph (with its 2-ring) is only the candidate set of step 6, which keeps a triangle only when the
// tangent-plane Delaunay umbrellas of all three corners agree. A missing true neighbour corrupts
// the umbrellas of both ends (a wrong, too large cell), while a superfluous candidate is simply not
// a Delaunay neighbour and has no effect. So the certification must err on the side of keeping
// pairs; the "corner contact" filter of §2.5 removes exactly the near-co-circular diagonals whose
// fate step 6 decides geometrically anyway. w_min = 1 is the default for that reason; the witness
// count is kept so that callers (and step 6 diagnostics) can be stricter.
//
// Output: the certified graph over site-local indices 0..m-1 (site i = point sites[i]) as a
// CsrGraph (rows ascending), with a parallel array of witness counts.
// Algorithm: bucket points by owner (counting sort), then per site (in parallel) list the owners of
// the graph neighbours of its region's points, sort and run-length count them locally. Each site's
// row depends only on the input, so the result is identical for any thread count.
// Complexity O(n + |E| + sum of small sorts); memory O(n + |E_sites|); thread-local scratch only.
// Thread-safety: reentrant; runs in the caller's task arena.
#pragma once
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "lfsrecon/core/types.hpp"
#include "lfsrecon/graph/csr_graph.hpp"

namespace lfsrecon {

struct SiteAdjacencyOptions {
  std::uint32_t w_min = 1;  ///< witness edges needed for a certified pair (>= 1)
};

struct SiteAdjacencyDiagnostics {
  std::size_t sites = 0;
  std::size_t witnessed_pairs = 0;   ///< unordered site pairs with >= 1 witness edge
  std::size_t certified_pairs = 0;   ///< pairs with >= w_min witnesses
  std::size_t witness_edges = 0;     ///< graph edges joining two regions
  std::size_t unowned_points = 0;    ///< points with owner == invalid_index
  std::size_t max_degree = 0;        ///< largest certified degree of a site
};

struct SiteAdjacency {
  std::vector<index_t> sites;             ///< m sites (point indices), in the caller's order
  CsrGraph graph;                         ///< certified pairs over site-local indices
  std::vector<std::uint32_t> witnesses;   ///< parallel to graph.neighbours
  /// Region index: points owned by site i are region_points[region_offsets[i] .. region_offsets[i+1]),
  /// ascending point index. Step 7 reuses it.
  std::vector<std::size_t> region_offsets;
  std::vector<index_t> region_points;
  SiteAdjacencyDiagnostics diagnostics;

  /// Site-local index of an adjacency (a, b) in graph.neighbours, or SIZE_MAX.
  [[nodiscard]] std::size_t find(index_t a, index_t b) const noexcept;
};

/// `owner[v]` is the owning site (a point index listed in `sites`) or invalid_index. Throws
/// Error(invalid_argument) when owner.size() != graph.vertex_count(), a site is out of range or
/// repeated, an owner is not a site, or w_min == 0.
SiteAdjacency site_adjacency(const CsrGraph& graph, std::span<const index_t> sites, std::span<const index_t> owner,
                             const SiteAdjacencyOptions& options = {});

}  // namespace lfsrecon
