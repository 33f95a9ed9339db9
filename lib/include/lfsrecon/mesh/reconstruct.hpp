// The whole reconstruction (Algorithm 1 of Dumitriu et al. with the boundary-aware step 1 of
// Scheffer & Vahrenhold): kNN -> φ -> neighbourhood graph -> hop-stable subsample -> graph Voronoi
// -> certified adjacencies -> faces -> reinsertion, each stage a free function of its own header;
// this header only chains them, times them, reports progress and collects diagnostics. The
// stages run one after the other on the calling thread, each parallel inside; the reinsertion's
// insertion order, which needs only the coordinates and the Voronoi regions, is built by a task
// beside the adjacency and faces stages, and any wait for it counts as reinsertion time.
//
// The stages work on a copy of the finite points in spatial order (core/spatial_order.hpp), so
// that their per-point arrays are read with locality whatever the input's order (measured, 1e6-point
// blue-noise torus in its sampler's order, 2 threads: 6.75 s -> 4.10 s; shuffled 7.06 -> 3.98 s).
// Contract: the output mesh's vertices are the input points, in input order (mesh.vertices has
// 3n doubles, also for points that are not used). Points with a non-finite coordinate, duplicates
// (all but one of each cluster of coincident or near-coincident points, see clean/clean_points.hpp),
// outliers and points whose φ is degenerate take no part and are listed in `excluded`. The
// cleaning runs inside the "knn" stage (its time and progress are the kNN's). Output is manifold (every edge
// in one or two triangles, every vertex link one disk or one half-disk), without degenerate or
// duplicate triangles, consistently oriented per orientable component. Same output for any
// thread count: every stage is deterministic. Any scale: where the points' extent lies outside
// [2^-32, 2^32] the stages work on a copy scaled by a power of two (exact) and φ is scaled back,
// so a sample at 1e-300 or 1e300 gives the topology it gives at 1 and exactly scaled φ (the
// triangles may differ: the subsample's priorities hash the coordinates' bits).
// Errors: Error(cancelled) when the progress callback returns false; Error(invalid_argument) for
// options out of range. Runs in the caller's tbb::task_arena.
// Complexity: O(n k) time for the local stages, dominated by kNN and φ; memory O(n (k + degree)).
// Memory: each stage's arrays are freed when the last stage reading them ends (the kNN distances
// after φ, the kNN rows after the graph, the subsample and adjacency before reinsertion, the graph
// and regions after it) and the outputs are allocated last. Measured peak RSS of the CLI (which
// hands its input over, see the second overload) on a jittered torus, k = 16, 2 threads: 280 / 274
// / 273 B/point at 1e6 / 1e7 / 3e7 points (2026-12-20), reached in the kNN stage (12 B per neighbour beside the
// working copy); the reinsertion, the peak before, no longer copies the points or its vertices.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "lfsrecon/adjacency/site_adjacency.hpp"
#include "lfsrecon/clean/clean_points.hpp"
#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/faces/site_faces.hpp"
#include "lfsrecon/graph/neighbourhood_graph.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/lfs/estimate_lfs.hpp"
#include "lfsrecon/reinsert/reinsert_points.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"
#include "lfsrecon/voronoi/graph_voronoi.hpp"

namespace lfsrecon {

/// Called between and inside stages with the stage name and the overall fraction done in [0, 1]
/// (monotone), from the thread that called reconstruct. Return false to cancel.
using ProgressCallback = std::function<bool(std::string_view stage, double fraction)>;

struct ReconstructOptions {
  CleanOptions clean{};                   ///< duplicates merged, outliers removed (each can be turned off)
  KnnOptions knn{};                       ///< k = 16, WSPD
  LfsOptions lfs{};
  NeighbourhoodGraphOptions graph{};      ///< c = 2.5
  unsigned hops = 3;                      ///< k of the k-hop-stable subsample
  /// When the faces stage finds the sites too sparse for the surface (interior loops, or isolated
  /// sites it had to absorb), subsample again with one hop less (down to 1) and redo the stages up
  /// to the faces; when more than 2% of the final mesh's triangle sides are no graph edge
  /// (diagnostics long_sides) or one is more than three times the graph's reach
  /// (very_long_sides), or the final mesh separates what the neighbourhood graph connects
  /// (split_components) or has holes without boundary flags (unflagged_loops), the same from the
  /// subsample to the reinsertion. When the last round (1 hop) still shows such defects, the
  /// coarser rounds are finished too, and one with at most half the defects and at most 0.5% of
  /// the points more unused is kept instead (a finer subsample can mesh noise or thin parts
  /// worse). Costs up to three more rounds at the default 3 hops, only on inputs that are warned of.
  bool adaptive_hops = true;
  SiteAdjacencyOptions adjacency{};
  SiteFacesOptions faces{};
  ReinsertOptions reinsert{};
  std::uint64_t seed = 0;                 ///< mixed into the coordinate-derived priorities
  /// Work on a copy of the points in spatial order (core/spatial_order.hpp) instead of the input's
  /// order: the same kind of mesh, but every stage reads its arrays with locality on any input
  /// (off: the stages see the input order, and a shuffled input is much slower).
  bool reorder_spatially = true;
  ProgressCallback progress{};
};

struct StageTime {
  std::string name;  ///< knn, lfs, graph, subsample, voronoi, adjacency, faces, reinsert
  double seconds = 0;
};

struct ReconstructDiagnostics {
  std::size_t points = 0, non_finite = 0, degenerate = 0, unused = 0;
  std::size_t duplicates = 0;  ///< coincident or near-coincident points merged into another (excluded)
  std::size_t outliers = 0;    ///< points removed as outliers (excluded)
  CleanDiagnostics clean;
  std::size_t sites = 0, site_triangles = 0;
  unsigned hops_used = 0;      ///< the subsample's hop count after adaptive_hops (= options.hops if not lowered)
  /// Triangle sides of the mesh (an interior edge counts twice) longer than c max(φ) of their ends,
  /// i.e. no neighbourhood-graph edge under the paper's rule. <= 0.2% of the sides on correct
  /// meshes of the fixtures; a large share means triangles that bridge the sample (a site mesh too
  /// coarse for the surface, noise, undersampling). Above 2% adaptive_hops refines the subsample.
  std::size_t long_sides = 0;
  /// Of those, the sides longer than 3 c max(φ) of their ends: a triangle that spans what no
  /// graph edge comes near, across a thin part or a tight bend (a flat ellipsoid's rim, bunny00's
  /// ear tip at 2 hops). 0 on the fixtures' blue-noise and noisy meshes (the largest side
  /// 2.94 c max(φ)); above 0 adaptive_hops refines the subsample.
  std::size_t very_long_sides = 0;
  std::size_t mesh_components = 0;   ///< components of the final mesh (through shared vertices)
  /// Components of the final mesh beyond the groups that the neighbourhood graph joins (a pair of
  /// components joins when >= 8 graph edges run between them): the mesh separated one surface.
  /// 0 on correct meshes; above 0 adaptive_hops refines the subsample.
  std::size_t split_components = 0;
  /// Boundary loops of the final mesh with fewer than a quarter of their vertices flagged as
  /// boundary by the φ stage: holes without boundary evidence. Above 0 adaptive_hops refines.
  std::size_t unflagged_loops = 0;
  LfsDiagnostics lfs;
  NeighbourhoodGraphDiagnostics graph;
  SubsampleDiagnostics subsample;
  GraphVoronoiDiagnostics voronoi;
  SiteAdjacencyDiagnostics adjacency;
  SiteFacesDiagnostics faces;
  ReinsertDiagnostics reinsert;
};

struct Reconstruction {
  TriangleMesh mesh;                                  ///< vertices = the input points, in input order
  std::vector<std::vector<index_t>> boundary_loops;   ///< vertex sequences of the boundary
  bool orientable = true;
  std::vector<index_t> excluded;                      ///< non-finite, duplicate, outlier or degenerate input points
  std::vector<double> phi;                            ///< φ per input point (NaN where excluded)
  std::vector<float> normals;                         ///< 3n PCA normals (0 where excluded)
  std::vector<std::uint8_t> is_boundary;              ///< n, from the φ stage
  std::vector<StageTime> stages;
  ReconstructDiagnostics diagnostics;
  /// What the caller should know before trusting this mesh, one sentence each (empty when nothing
  /// is suspicious; measured empty on seven fixture shapes, 20k blue-noise points with normal noise
  /// up to 1 spacing (the sphere up to 1.5), and on the bunny and kitten scans): holes the sample does not explain, subsample sites left unmeshed,
  /// triangles that bridge the sample, mesh components the neighbourhood graph connects, holes
  /// without boundary flags,
  /// input points that are not vertices of the mesh. Each names its count and the diagnostics
  /// field it comes from. See result_warnings.
  std::vector<std::string> warnings;
};

/// The warnings of a reconstruction of `input_points` points from its diagnostics (pure; O(1)).
/// Rules: input_points == 0 (an empty input); faces.interior_loops > 0 after the subsample was refined as far as adaptive_hops goes
/// (loops without boundary evidence: what a sample too noisy, too sparse or too sharp for its
/// spacing leaves, e.g. Gaussian noise of 2 spacings on a sphere); faces.isolated_sites > 0 where
/// points are left out too (the reinsertion covers such sites on correct meshes); more
/// than 10% of the points merged as duplicates (e.g. coordinates stored coarser than the spacing:
/// a unit sphere moved to 1e15, where a double's step is 0.125); more than 0.5% of the points
/// unused, merged duplicates not counted (the fixtures leave at most 0.11%
/// out, at 1 spacing of noise); more than 2% of the sides of the mesh's `triangles` triangles
/// longer than the graph's reach (long_sides; skipped when `triangles` is 0); split_components > 0;
/// unflagged_loops > 0.
std::vector<std::string> result_warnings(const ReconstructDiagnostics& diagnostics, std::size_t input_points,
                                         std::size_t triangles = 0);

Reconstruction reconstruct(const PointView& points, const ReconstructOptions& options = {});

/// reconstruct() on packed x y z doubles the caller hands over (3n values; the vector is left
/// empty, also when this throws): the same result, but `xyz` is freed as soon as the working copy exists, before the kNN
/// stage, so the input does not count twice at the memory peak (24 bytes per point less; the CLI
/// uses this). Without a working copy (reorder_spatially off, every point finite) it is read in
/// place and freed at the end. Throws Error(invalid_argument) when xyz.size() is not a multiple of 3.
Reconstruction reconstruct(std::vector<double>&& xyz, const ReconstructOptions& options = {});

}  // namespace lfsrecon
