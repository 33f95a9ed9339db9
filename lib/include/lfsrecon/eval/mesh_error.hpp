// Geometric error between a triangle mesh and a reference surface: exact point-triangle distance,
// a BVH over triangles for point-to-mesh distance, deterministic samplers on meshes, and the
// summary statistics (max, p99, mean) used by evaluate_mesh.
// Complexity: BVH build O(F log F); a distance query O(log F) for well-shaped meshes; samplers
// O(F + samples). Thread-safety: everything is const after construction; the batch functions run
// in parallel (caller's TBB arena) and return the same bytes for any thread count.
#pragma once
#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/core/types.hpp"

namespace lfsrecon {

/// Squared distance from p to the closed triangle abc; `closest` (optional) receives the nearest
/// point. Degenerate triangles (collinear or coincident corners) are handled as segments/points.
double point_triangle_distance2(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                const Eigen::Vector3d& c, Eigen::Vector3d* closest = nullptr);

/// Bounding-volume hierarchy over the triangles of a mesh (median split on the longest centroid
/// axis). Keeps its own copy of the triangle corners; the mesh may be destroyed afterwards.
class TriangleBvh {
 public:
  struct Hit {
    double dist2 = 0;                ///< squared distance (+inf for an empty mesh)
    index_t triangle = invalid_index;///< nearest triangle; ties go to the smaller index
    Eigen::Vector3d point = Eigen::Vector3d::Zero();
  };

  /// Throws Error(invalid_argument) when a triangle references a missing vertex.
  explicit TriangleBvh(const TriangleMesh& mesh);

  [[nodiscard]] Hit closest(const Eigen::Vector3d& p) const;
  [[nodiscard]] std::size_t triangle_count() const noexcept { return prim_.size(); }

  /// Euclidean distance of every point to the mesh (parallel).
  [[nodiscard]] std::vector<double> distances(const PointView& points) const;

 private:
  struct Node {
    double lo[3], hi[3];
    index_t first;  ///< leaf: first slot in prim_; inner: index of the right child (left = self + 1)
    index_t count;  ///< leaf: number of triangles; inner: 0
  };
  struct BuildPrim {
    double c[3];  ///< centroid
    index_t id;
  };
  void build(const TriangleMesh& mesh, std::size_t node, BuildPrim* base, std::size_t begin, std::size_t n);

  std::vector<Node> nodes_;
  std::vector<index_t> prim_;     ///< triangle ids in leaf order
  std::vector<double> corners_;   ///< 9 doubles per slot of prim_, in the same order
};

/// max, 99th percentile (nearest rank) and mean of a set of non-negative values; NaN when empty.
struct ErrorStats {
  double max = 0;
  double p99 = 0;
  double mean = 0;
  std::size_t count = 0;
};
ErrorStats error_stats(std::span<const double> values);

/// Points on the mesh used for mesh -> surface error: every vertex referenced by a triangle, plus
/// per triangle the barycentric grid of order `order` without its corners (order 2: the three edge
/// midpoints) and the centroid. order < 1 is treated as 1 (centroids only). Interleaved xyz.
std::vector<double> sample_mesh_barycentric(const TriangleMesh& mesh, int order);

/// `count` points distributed uniformly by area over the mesh, from a counter-based generator so
/// the result depends only on (mesh, count, seed). Interleaved xyz; empty for a zero-area mesh.
std::vector<double> sample_mesh_uniform(const TriangleMesh& mesh, std::size_t count, std::uint64_t seed);

/// Total area of the triangles.
double mesh_area(const TriangleMesh& mesh);

/// Mean distance of each point to its nearest other point (coincident points count as 0).
/// NaN for fewer than two points.
double mean_nn_spacing(const PointView& points);

}  // namespace lfsrecon
