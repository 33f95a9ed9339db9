// Internal to the reinsertion stage and the reconstruction (not installed): the order in which
// reinsert_points() inserts the points, split out because it reads only the coordinates and the
// Voronoi regions - not the site mesh - so the reconstruction builds it beside the adjacency and
// faces stages (mesh/reconstruct.cpp), and reinsert_points() beside its own site-mesh preparation.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <vector>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/reinsert/reinsert_points.hpp"

namespace lfsrecon::detail {

struct InsertionOrder {
  std::vector<std::uint64_t> key;  ///< coordinate_priorities(points, 0): ties everywhere in the stage
  std::vector<index_t> order;      ///< every owned point: (site's Morton code, hop, key) order
  std::vector<index_t> unowned;    ///< points no site owns, in index order
  std::vector<index_t> regions;    ///< sites owning points, in Morton order of their position
  std::vector<index_t> rank;       ///< rank[site]: its position in `regions` (n entries)
  Eigen::Vector3d lo = Eigen::Vector3d::Zero(), ext = Eigen::Vector3d::Ones();  ///< the Morton box
};

/// The order above. Throws Error(invalid_argument) for an owner >= n or a missing hop distance.
/// `key`: coordinate_priorities(points, 0) when the caller holds it already (copied instead of
/// recomputed; reconstruct with seed 0), else empty. O(n log n) (one parallel sort by key, two
/// counting sorts); deterministic for any thread count.
[[nodiscard]] InsertionOrder insertion_order(const PointView& points, std::span<const index_t> owner,
                                             std::span<const std::uint32_t> hop,
                                             std::span<const std::uint64_t> key = {});

/// reinsert_points() with its order given (built by insertion_order() on the same points and
/// regions); `with_vertices` false leaves the result's mesh.vertices empty, for a caller that has
/// the points already (reconstruct: the copy was 24 bytes per point at its memory peak).
[[nodiscard]] ReconstructedMesh reinsert_points_in_order(const PointView& points, const CsrGraph& graph,
                                                         std::span<const index_t> owner, std::span<const std::uint32_t> hop,
                                                         const SiteMesh& site_mesh, const ReinsertOptions& options,
                                                         std::span<const float> normals, std::span<const std::uint8_t> boundary,
                                                         InsertionOrder&& order, bool with_vertices = true);

}  // namespace lfsrecon::detail
