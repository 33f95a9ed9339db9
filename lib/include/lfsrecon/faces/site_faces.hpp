// Step 6 of Algorithm 1: faces of the site mesh from the certified adjacencies ("umbrella
// consensus") [proposal, pipeline.md §2.6 gives two alternatives; this is the lead's umbrella
// design with exact cells].
//
// 1. Umbrella of each site a: its candidates - the certified neighbours and their certified
//    neighbours (2-ring) - are projected into a's tangent plane (PCA normal at a) and a's cell is
//    clipped by the half-planes x.q'_b <= |ab|^2 / 2 with the 3D length (RestrictedVoronoiCell,
//    exact combinatorics). Why the 2-ring: hop-metric regions of four sites around a quad touch
//    along one diagonal only, often not the Delaunay one; with the 1-ring alone the umbrellas of
//    the quad's corners then contradict each other (measured: 4 holes on a 3000-point sphere,
//    none with the 2-ring). Why 3D lengths: the cell vertex of neighbours (b, c) is where the line
//    of points equidistant from a, b, c meets a's tangent plane, so on a sphere every umbrella is a
//    fan of the 3D Delaunay (convex hull) triangulation whatever the tangent plane; the umbrellas of
//    different sites agree far more often than with projected 2D distances.
//    Consecutive cell edges (b, c) form a wedge that *proposes* triangle (a, b, c) unless it is
//    open: the vertex lies on the start box (unbounded cell), farther than max_circumradius_ratio
//    times the longer of |ab|, |ac|, or the angle b-a-c exceeds theta_open (surface boundary).
// 2. Consensus: a triangle is kept iff all three corners propose it. An edge is then in <= 2
//    triangles (both must be wedges next to it in each endpoint's single umbrella), so the only
//    defects are holes where umbrellas disagree and vertices whose kept wedges form several fans.
// 3. Repair: holes are traced from the gaps of the umbrellas (a gap pairs the two boundary edges
//    of one missing run of wedges at a site, which is well defined even at pinched sites). A loop is
//    a disagreement hole, and is filled, when it is short (<= max_fill_loop sites) and fewer than
//    half its corners are boundary evidence (the gap holds an open wedge, and, when φ-stage boundary
//    flags are given, the site's region holds a flagged point). A longer loop (up to
//    max_fill_loop_narrow sites) is filled only when it is a slit - every edge of its patch at most
//    max_slit_width times its longest loop edge - and, flags being given, fewer than half its sites'
//    regions hold a flagged point (rows of disagreeing umbrellas leave such slits on regular mesh
//    vertex sets, 13-17 sites long on libcgal-demo's knot1 and fandisk; a real narrow hole's rim
//    is flagged: 0.69 of the sites on mech-holes-shark's, 0-0.24 on those slits). No loop is filled
//    whose sites' regions all hold flagged points when the patch would cover an empty disk of
//    more than hole_empty_radius local spacings (all but one or two: hole_empty_radius_most_flagged):
//    that is a real hole a few sites across (a disagreement hole's regions cover its patch with
//    points). Filling: min-max-angle dynamic
//    programme over triangulations of the loop, triangles positively oriented in the loop's Newell
//    plane, never creating an edge that exists; the patch must agree with the BFS orientation of
//    every triangle on the loop (else the loop runs around a fold and gluing a disk would make the
//    surface non-orientable: refused). Then pinched vertices lose all but their largest fan and
//    short loops are filled again (repair_rounds); a final pinch removal guarantees a manifold.
//    Sites still in no triangle are then absorbed without changing the topology: into the
//    triangle of their 2-ring they lie over (1-to-3 split), else onto the boundary edge they lie
//    beyond (one new triangle); see absorb_isolated_sites in site_faces.cpp.
//    Last, an edge whose regions do not touch (a 2-ring candidate) is flipped to the other diagonal
//    of its quad when that pair is certified by at least as many witness edges as the quad's
//    weakest side, i.e. is no corner contact: where the sites are sparser than the surface is
//    thin, the umbrellas join a front site to a back site by a chord through the part, over a rim
//    pair whose regions share a long interface (the bunny's ear tip); see flip_uncertified_edges.
// 4. Orientation by BFS per component; a non-orientable component (Möbius) is reported and left
//    valid. Boundary loops are traced on the result.
// Triangles use point indices. Complexity: O(sum over sites of d^2) for umbrellas (d = 2-ring
// size, ~20; exact clipping), O(F log F) for repair; umbrellas are parallel (TBB), everything else is
// sequential over the (small) site mesh. Deterministic for any thread count.
// Thread-safety: reentrant; runs in the caller's task arena.
#pragma once
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "lfsrecon/adjacency/site_adjacency.hpp"
#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/faces/mesh_ops.hpp"

namespace lfsrecon {

struct SiteFacesOptions {
  double theta_open_deg = 150.0;        ///< a wedge wider than this is open (surface boundary)
  double max_circumradius_ratio = 2.0;  ///< wedge open when |cell vertex| > ratio * max(|ab|, |ac|)
  std::size_t max_fill_loop = 12;       ///< longest disagreement hole that is filled
  std::size_t max_fill_loop_narrow = 48;  ///< longest slit filled (loops longer than max_fill_loop: see above)
  double max_slit_width = 2.0;            ///< slit: every edge of the patch <= this x the loop's longest edge
  int repair_rounds = 3;                ///< rounds of (pinch removal, fill) after the umbrella fill
  /// A loop whose sites' regions all hold boundary-flagged points is left open when its fill would
  /// cover an empty disk of more than this many local sample spacings (a real hole; see
  /// site_faces.cpp). 0: every eligible loop is filled.
  double hole_empty_radius = 2.5;
  /// The same for a loop with one or two of its sites (at most a quarter) unflagged (0: such
  /// loops are filled).
  double hole_empty_radius_most_flagged = 4.0;
};

struct SiteFacesDiagnostics {
  std::size_t sites = 0;
  std::size_t degenerate_sites = 0;       ///< no usable normal or fewer than 2 neighbours
  std::size_t truncated_umbrellas = 0;    ///< more certified neighbours than a cell holds (nearest kept)
  std::size_t proposed_wedges = 0;
  std::size_t open_wedges = 0;
  std::size_t consensus_triangles = 0;    ///< triangles proposed by all three corners
  std::size_t holes_filled = 0;
  std::size_t fill_triangles = 0;
  std::size_t holes_not_filled = 0;       ///< loops of the result that are short and interior-looking (fill refused)
  std::size_t holes_kept_open = 0;        ///< fills refused because the patch would cover an empty, flagged hole
  /// Loops of the result, of any length, with fewer than half their sites showing boundary
  /// evidence: holes the rules could not close. Measured 0 on the nine 20k blue-noise fixtures;
  /// > 0 where the sites are too sparse for the surface (bunny and kitten scans at hops 3, whose
  /// loops close with a finer subsample): a signal for the caller to refine.
  std::size_t interior_loops = 0;
  std::size_t pinch_triangles_removed = 0;
  std::size_t sites_absorbed = 0;         ///< isolated sites put into a triangle (split) or onto a boundary edge
  std::size_t uncertified_flips = 0;      ///< chords no region interface witnesses flipped to their quad's certified diagonal
  std::size_t components = 0;
  std::size_t non_orientable_components = 0;
  std::size_t isolated_sites = 0;         ///< sites in no triangle (after absorption)
};

struct SiteMesh {
  std::vector<Triangle> triangles;                  ///< point indices, consistently oriented per component
  std::vector<std::vector<index_t>> boundary_loops; ///< point indices
  bool orientable = true;
  SiteFacesDiagnostics diagnostics;
};

/// `normals`: 3 floats per point (unit, unoriented; only the sites' are read). `is_boundary`: empty,
/// or one flag per point from the φ stage. Throws Error(invalid_argument) on size mismatches or
/// options out of range.
SiteMesh site_faces(const PointView& points, std::span<const float> normals, const SiteAdjacency& adjacency,
                    std::span<const std::uint8_t> is_boundary = {}, const SiteFacesOptions& options = {});

}  // namespace lfsrecon
