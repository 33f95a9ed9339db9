// Small combinatorial tools on triangle soups over point indices, shared by steps 6 and 7:
// edge table, consistent orientation by BFS, boundary-loop tracing, and "pinch" repair (a vertex
// whose incident triangles form several fans). Plain data in, plain data out.
// Complexity: O(F log F) (one sort of the 3F half-edges) unless noted. Sequential; deterministic.
// Thread-safety: pure functions.
#pragma once
#include <array>
#include <cstddef>
#include <span>
#include <vector>

#include "lfsrecon/core/types.hpp"

namespace lfsrecon {

using Triangle = std::array<index_t, 3>;

struct OrientationReport {
  std::size_t components = 0;               ///< triangle components connected through manifold edges
  std::size_t non_orientable_components = 0;
  std::size_t flipped = 0;                  ///< triangles whose orientation was reversed
  [[nodiscard]] bool orientable() const noexcept { return non_orientable_components == 0; }
};

/// Reverses triangles so that, within each component, every manifold edge is traversed in opposite
/// directions by its two triangles (BFS from the lowest triangle of each component). On a
/// non-orientable component a consistent orientation does not exist: the BFS orientation is kept
/// (valid mesh, inconsistent along one seam) and the component is counted. Edges in > 2 triangles
/// do not connect. Requires no degenerate triangles.
OrientationReport orient_triangles(std::span<Triangle> triangles);

/// Boundary loops (vertex sequences, first vertex not repeated) of an edge-manifold mesh without
/// pinched vertices: every boundary vertex then has exactly two boundary edges. At a vertex with
/// more (a pinch) the smallest unused continuation is taken. Loops start at their smallest vertex
/// and are ordered by it; direction: towards the smaller of the two neighbours.
std::vector<std::vector<index_t>> boundary_loops(std::span<const Triangle> triangles);

/// Number of vertices whose incident triangles do not form exactly one fan (a disk or a half-disk),
/// edges in more than two triangles included.
std::size_t count_non_manifold_vertices(std::span<const Triangle> triangles);

/// While some vertex has several fans, deletes the triangles of all but its largest fan (ties: the
/// fan holding the smallest triangle index stays). Returns the number of triangles deleted; the
/// survivors keep their order. Terminates (every round deletes) and leaves no such vertex.
std::size_t remove_pinches(std::vector<Triangle>& triangles);

}  // namespace lfsrecon
