// Combinatorial facts of a triangle mesh: counts of vertices, edges, faces, boundary edges and
// loops, non-manifold edges and vertices, components, Euler characteristic, orientability, and
// degenerate and duplicate faces. This is the "truth" every reconstruction is judged against.
// Complexity: O(V + F) apart from per-vertex sorts of tiny fans (edge table by counting sort on
// the smaller endpoint, no map per edge); about 0.1 s for a 1M-face mesh on 2 cores.
// Thread-safety: a pure function of its input; parallel inside (the caller's TBB arena) and
// bit-identical for any thread count.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/core/types.hpp"

namespace lfsrecon {

/// Counting rules:
///  * A face with a repeated vertex index ("combinatorially degenerate") is counted in `faces` and
///    `degenerate_faces` and takes part in nothing else. Every other face, zero-area ones included,
///    is a proper face of the complex.
///  * A vertex is "used" when a proper face references it; the others are `isolated_vertices`.
///  * euler_characteristic = used vertices - edges + proper faces.
///  * A used vertex is manifold when its incident faces form exactly one closed fan (disk) or one
///    open fan (half-disk); a vertex on a non-manifold edge is therefore non-manifold.
///  * Boundary curves are traced along boundary edges; at each vertex the curve continues with the
///    boundary edge reached by turning around the vertex through the faces of the fan it arrived
///    in, so two disks touching at one boundary vertex give two loops, not one figure eight. Where
///    a non-manifold edge stops the turn, the smallest unused boundary edge at the vertex is taken.
///    Curves that cannot close (only possible next to non-manifold edges) are open chains.
struct MeshTopology {
  std::size_t vertices = 0;             ///< all mesh vertices (used + isolated)
  std::size_t isolated_vertices = 0;    ///< vertices referenced by no proper face
  std::size_t faces = 0;                ///< all triangles
  std::size_t edges = 0;                ///< distinct undirected edges of proper faces
  std::size_t non_manifold_edges = 0;   ///< edges in more than 2 faces
  std::size_t non_manifold_vertices = 0;
  std::size_t boundary_edges = 0;       ///< edges in exactly 1 face
  std::size_t boundary_loops = 0;       ///< closed boundary curves
  std::size_t open_boundary_chains = 0; ///< boundary curves that could not close
  std::size_t components = 0;           ///< face components connected through shared vertices
  std::int64_t euler_characteristic = 0;
  /// Every component can be oriented consistently; a component with a non-manifold edge counts
  /// as non-orientable.
  bool orientable = true;
  std::size_t non_orientable_components = 0;
  /// Every edge with exactly two faces is traversed in opposite directions by them, and the mesh
  /// is orientable.
  bool consistently_oriented = true;
  std::size_t degenerate_faces = 0;     ///< repeated index, or |cross| <= 1e-12 * (longest edge)^2
  std::size_t duplicate_faces = 0;      ///< faces whose vertex set equals an earlier face's
  /// Boundary curves as vertex sequences: closed loops first-vertex-not-repeated (one vertex per
  /// edge), open chains with both end vertices. Ordered by their smallest-id starting edge.
  std::vector<std::vector<index_t>> boundary_curves;
  std::vector<bool> boundary_curve_closed;  ///< parallel to boundary_curves
};

/// Throws Error(invalid_argument) when a triangle references a vertex index >= vertex_count(),
/// naming the triangle.
MeshTopology mesh_topology(const TriangleMesh& mesh);

}  // namespace lfsrecon
