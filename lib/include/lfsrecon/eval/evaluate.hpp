// Evaluation of a reconstructed mesh: topology (mesh_topology), the share of input points that
// became vertices, and the two one-sided geometric errors against a reference (an analytic shape
// or a reference mesh), in units of the input's mean nearest-neighbour spacing; plus a compact
// JSON rendering without any JSON library.
// Complexity: O((F + S) log F) for F mesh faces and S surface samples. Thread-safety: a pure
// function of its inputs; parallel inside and bit-identical for any thread count.
#pragma once
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>

#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/eval/mesh_error.hpp"
#include "lfsrecon/eval/mesh_topology.hpp"
#include "lfsrecon/sample/surface.hpp"

namespace lfsrecon {

/// How many input points are vertices of at least one triangle (unreferenced vertices do not
/// count). Matching rule (exact, no tolerance):
///  * a point matches a vertex whose three double coordinates are equal to the point's (so -0.0
///    equals +0.0, and a NaN never matches);
///  * a float round trip is tolerated: when the point or the vertex holds values exactly
///    representable as float (float input, or a mesh/cloud that went through a float file), the
///    two also match when their coordinates rounded to float are equal.
/// Each input point counts once, however many vertices it matches. O((V + n) log V), parallel.
std::size_t count_points_used(const TriangleMesh& mesh, const PointView& points);

struct EvalOptions {
  PointView points;                             ///< input sample; empty: points_used unknown
  std::optional<ShapeParams> shape;             ///< analytic reference (exclusive with reference_mesh)
  const TriangleMesh* reference_mesh = nullptr; ///< reference mesh (exclusive with shape)
  /// Barycentric grid order for sampling the evaluated mesh (2: vertices + edge midpoints +
  /// centroids). See sample_mesh_barycentric.
  int mesh_sample_order = 2;
  /// Reference-surface samples per spacing^2 of area for surface -> mesh, clamped to
  /// [min_surface_samples, max_surface_samples]. 4 puts about 50 samples into a hole of radius 2.
  double surface_samples_per_unit_area = 4.0;
  std::size_t min_surface_samples = 20000;
  std::size_t max_surface_samples = 4000000;
  /// Error unit. > 0: use this value; otherwise the mean nearest-neighbour spacing of `points`.
  double spacing = 0;
  std::uint64_t seed = 0x1f5c0ffee;  ///< for the area-uniform reference samples
};

struct MeshEvaluation {
  MeshTopology topology;
  std::optional<double> points_used;           ///< fraction in [0, 1]; empty without points
  double spacing = 0;                          ///< the error unit (NaN when not needed/known)
  std::optional<ErrorStats> mesh_to_surface;   ///< mesh samples -> reference, in spacing units
  std::optional<ErrorStats> surface_to_mesh;   ///< reference samples -> mesh, in spacing units
  /// Faces folded over their neighbours: against an orientable analytic shape, for a consistently
  /// oriented mesh of one component, the faces whose normal points against the shape's normal at
  /// the centroid's closest point, when most faces point along it (or the reverse). A flap folded
  /// back onto the mesh is consistently oriented and close to the surface, so neither the
  /// topology nor the two errors see it. Empty when not defined (no shape, non-orientable shape,
  /// several components, inconsistent orientation).
  std::optional<std::size_t> folded_faces;
};

/// Throws Error(invalid_argument) when both a shape and a reference mesh are given, when a
/// reference is given but no error unit can be formed (fewer than two points, zero spacing and no
/// options.spacing), or when a mesh references missing vertices.
MeshEvaluation evaluate_mesh(const TriangleMesh& mesh, const EvalOptions& options);

/// One JSON object with exactly the keys vertices, faces, edges, non_manifold_edges,
/// non_manifold_vertices, boundary_edges, boundary_loops, components, euler_characteristic,
/// orientable, degenerate_faces, duplicate_faces, points_used, mesh_to_surface, surface_to_mesh;
/// the last two are {"max","p99","mean"} or null. Doubles as %.17g, non-finite values as null.
std::string to_json(const MeshEvaluation& evaluation);

}  // namespace lfsrecon
