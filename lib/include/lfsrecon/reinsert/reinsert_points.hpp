// Step 7 of Algorithm 1: reinsertion of S \ S_sub into the site mesh (Funke-Ramos style,
// [proposal] pipeline.md §2.7; their routine was not readable).
//
// Every non-site point p is located in the current mesh by a walk that starts at the triangles of
// an already inserted graph neighbour of p one hop closer to p's site (so walks are O(1) long): in
// each triangle the barycentric coordinates of p's projection onto the triangle's plane decide
// (they are ratios of areas, independent of the triangle's orientation, so walks cross the seam of
// a Möbius strip); when that walk and the search around its start find no triangle, the walk and
// search start again from the nearest inserted graph neighbour, before the search's clamp to the
// nearest triangle is taken. Then:
//   * inside: split the triangle into 3, or the edge into 2 (+2) when a coordinate is within a
//     relative tolerance of 0 (keeps zero-area triangles out on lattices);
//   * beyond a boundary edge: a new boundary triangle (grows the mesh to the true boundary: the
//     site mesh stops short of it), on the edge near the walk's exit that p sees under the widest
//     angle among those where the triangle fits into the free angle at both ends (no overlap) and
//     agrees with the PCA normals, and whose two new edges are neighbourhood-graph edges (else p
//     waits for a retry round, when its neighbours are in; the last round drops that rule); a crack
//     left at a boundary vertex (free angle < 60 degrees) is closed by an ear along a graph edge.
//     Where p lies over the middle of a boundary edge, just beyond it or (flagged by the φ stage)
//     just inside it, it splits that edge instead, so the chord leaves the boundary;
//   * on an existing vertex (exact duplicate): skipped, counted; p above a vertex of the coarse mesh
//     (its projection misses every adjacent triangle, the normal cone of a convex vertex): the
//     adjacent triangle with the largest smallest barycentric coordinate takes it.
// After each insertion the star of p is made locally Delaunay by Lawson flips with the intrinsic
// criterion: edge (x,y) of (x,y,z),(y,x,w) is flipped when cot(z) + cot(w) < 0 (angles from 3D
// edge lengths), unless it is a boundary edge, the new edge exists already, or the flip folds the
// surface (new normals at more than 120 degrees to each other or against the old pair). On a
// non-orientable mesh an edge on the orientation seam is flipped after reversing one triangle
// (moving the seam). A global flip pass runs on the site mesh
// first and on the final mesh last, so a planar sample gives its Delaunay triangulation. Given the
// PCA normals, the fold test of a quad next to the boundary is theirs (convex quad in their
// tangent plane, new triangles within 60 degrees of them), not the triangles' own normals, which
// there belong to slivers. Then edges that are no graph edge are flipped away where a single flip
// can, so are edges whose two triangles face opposite ways (a folded flap) where the quad's other
// diagonal unfolds them, and the boundary is carved: boundary triangles with a long boundary edge
// (chords over concave stretches), a flat apex, or folded over both inner neighbours are peeled
// while that keeps the mesh manifold and every point used.
// Splits, attachments and flips keep the mesh an oriented manifold (the site mesh is re-oriented
// breadth-first from its first triangle in key order, which keeps the orientation of an orientable
// component), the Euler characteristic and the number of boundary loops unchanged.
//
// Before the insertions every boundary chord of the site mesh is split by the unplaced point of
// the nearby Voronoi regions (its ends' and their graph neighbours') farthest beyond its middle,
// recursively, so the boundary follows the sample's front while the site triangles are fat.
//
// Order: points sorted by (Morton code of the site, hop, point key) - region by region, centre
// out; code and keys come from the coordinates, so the input order does not matter. Region-parallel
// (pipeline.md §2.7): consecutive regions form blocks of about `region_points` points; the blocks
// insert in parallel, each confined to the triangles whose vertices are all its own, and defer
// any point whose walk, split or attachment would reach beyond them (a flip across a border waits
// for the end of the round); a second parallel round with blocks cut along a shifted Morton order
// takes most deferred points, and the rest are inserted sequentially in order. Deterministic for
// any thread count (the blocks depend on the input only). Points whose walk fails are retried after the others (three rounds; the last
// may attach where the mesh already folds rather than leave the point out).
// Complexity: O(n log n) for the order (one parallel sort by key, two counting sorts), O(n)
// expected for the insertions (O(1) walk and flips per point).
// Memory: positions copy + 3 index triples per triangle + one triangle per vertex; in the parallel
// rounds each block's slot range (2.125 triangles per point) and 2-byte block ids per point and
// per triangle.
// Thread-safety: reentrant; parallel inside (oneTBB, the caller's arena).
#pragma once
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/faces/mesh_ops.hpp"
#include "lfsrecon/faces/site_faces.hpp"
#include "lfsrecon/graph/csr_graph.hpp"

namespace lfsrecon {

struct ReinsertOptions {
  double on_edge_tolerance = 1e-9;  ///< barycentric coordinate below which p is put on the edge
  double fold_cos = -0.5;           ///< flips/attachments with normals below this cosine are refused
  /// A boundary triangle (y, x, p) is attached only if its normal is within acos(attach_cos) of the
  /// triangle it grows from: on a twisted boundary (Möbius) looser values let the boundary fold
  /// back over itself in long slivers.
  double attach_cos = -0.5;
  std::size_t max_walk = 512;       ///< triangles visited by one location walk
  bool delaunay_passes = true;      ///< global flip pass before and after the insertions
  /// Boundary carving after the insertions (see reinsert_points.cpp): a boundary triangle whose
  /// boundary edge is over twice the local edge length, whose apex angle exceeds
  /// peel_angle_degrees, or which is folded over both inner neighbours, is removed when that keeps
  /// the mesh manifold.
  bool peel_boundary = true;
  double peel_angle_degrees = 150.0;
  /// Before the insertions, split each boundary edge of the site mesh from outside by the point
  /// of its ends' Voronoi regions farthest beyond its middle part (or a boundary-flagged point just
  /// inside it), recursively, so that the boundary follows the sample's front before the interior
  /// fills in.
  bool refine_boundary = true;
  /// Region-parallel insertion: the regions are cut into blocks of about this many points to
  /// insert (fixed by the input, not by the thread count, so the mesh is the same for any number
  /// of threads); blocks insert in parallel, each in its own part of the mesh, and what reaches
  /// into another block's part goes to a second round of differently cut blocks, then in order.
  /// Fewer than this many points, or 0: sequential; up to twice as many: two blocks.
  std::size_t region_points = 65536;
};

struct ReinsertDiagnostics {
  std::size_t inserted = 0;
  std::size_t triangle_splits = 0;
  std::size_t edge_splits = 0;
  std::size_t boundary_attachments = 0;
  std::size_t duplicates = 0;          ///< coincide with a mesh vertex: not inserted
  std::size_t locate_failures = 0;     ///< still not inserted after the retries
  std::size_t walk_failures = 0;       ///< attempts (retries included) where no triangle was found
  std::size_t attach_refusals = 0;     ///< attempts refused because the boundary triangle would fold
  std::size_t clamped_locations = 0;   ///< p in the normal cone of a convex vertex: nearest triangle used
  std::size_t vertex_hits = 0;         ///< attempts whose projection stayed on a vertex in every plane
  std::size_t unowned = 0;             ///< owner == invalid_index (isolated / degenerate): not inserted
  std::size_t flips = 0;
  std::size_t flips_refused_existing = 0;
  std::size_t flips_refused_fold = 0;
  std::size_t seam_moves = 0;          ///< Möbius-type seam moved to flip an edge on it (non-orientable only)
  std::size_t long_edge_flips = 0;     ///< non-graph edges flipped away (needs the PCA normals)
  std::size_t fold_flips = 0;          ///< edges of folded triangle pairs flipped (needs the PCA normals)
  std::size_t attach_fallbacks = 0;    ///< attachments where no edge fit the free angles (the mesh folded already)
  std::size_t ears_closed = 0;         ///< cracks at a boundary vertex closed by an ear triangle
  std::size_t boundary_splits = 0;     ///< site boundary edges split from outside before the insertions (in `inserted`)
  std::size_t peeled = 0;              ///< boundary triangles carved away after the insertions
  std::size_t regions = 0;             ///< blocks of the region-parallel phase (1: sequential)
  std::size_t deferred = 0;            ///< points the first parallel round left to the second
  std::size_t deferred_twice = 0;      ///< points the second round left to the sequential phase
  bool flip_cap_reached = false;       ///< safety cap on flips hit (mesh still valid, maybe not Delaunay)
};

struct ReconstructedMesh {
  TriangleMesh mesh;                                 ///< vertices: all input points, in input order
  std::vector<std::vector<index_t>> boundary_loops;  ///< vertex sequences
  bool orientable = true;
  std::size_t used_points = 0;                       ///< vertices in at least one triangle
  ReinsertDiagnostics diagnostics;
};

/// `graph`, `owner`, `hop` as produced by steps 2 and 4 (size n); `site_mesh` from step 6;
/// `normals`: the φ stage's 3n PCA normals (unoriented), used by the fold tests next to the
/// boundary and the long-edge repair (empty: the triangles' own normals are used, no repair);
/// `boundary`: the φ stage's n boundary flags, which let the boundary refinement put flagged points
/// that lie just inside a chord on the boundary (empty, or not of size n: only points beyond a
/// chord are used).
/// Throws Error(invalid_argument) on size mismatches, a triangle index >= n, or an owner >= n (or
/// with an infinite hop).
ReconstructedMesh reinsert_points(const PointView& points, const CsrGraph& graph, std::span<const index_t> owner,
                                  std::span<const std::uint32_t> hop, const SiteMesh& site_mesh,
                                  const ReinsertOptions& options = {}, std::span<const float> normals = {},
                                  std::span<const std::uint8_t> boundary = {});

/// Global intrinsic-Delaunay flip pass on an oriented manifold triangle list (same flip rule as
/// above). Returns the number of flips. Exposed for tests and tools.
std::size_t delaunay_flip_pass(const PointView& points, std::vector<Triangle>& triangles,
                               const ReinsertOptions& options = {});

}  // namespace lfsrecon
