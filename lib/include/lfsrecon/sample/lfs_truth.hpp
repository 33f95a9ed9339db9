// True local feature size of the analytic test surfaces by Definition 2 of Scheffer & Vahrenhold:
//   lfs(x) = min(lfs_int(x), lfs_bd(x)),  lfs_int(x) = dist(x, M_Gamma),
//   lfs_bd(x) = min over boundary points y of ( dist(y, M_dGamma) + |x y| ),
// M_Gamma = medial axis of the surface (closure; boundary included), M_dGamma = medial axis of the
// boundary curve(s) as one set. Closed forms where they exist (see TRUTH.md); otherwise, or when
// asked, a numeric truth: both medial axes are sampled as centres of maximal empty balls
// ("shrinking balls") touching a dense surface / boundary sample, and distances are taken to those
// centres. Construction: O(N log N) for N dense points (~0.3 s at the defaults, parallel, TBB);
// a query costs one or two kd-tree searches. Deterministic (any thread count); const queries are
// thread-safe.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <vector>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/sample/surface.hpp"

namespace lfsrecon {

struct LfsTruthOptions {
  std::size_t surface_points = 20000;  ///< dense area-uniform sample whose maximal balls sample M_Gamma
  std::size_t boundary_points = 2048;  ///< dense points per boundary loop
  int boundary_ball_directions = 9;    ///< directions (n .. conormal .. -n) of balls touching the boundary
  int curve_ball_directions = 24;      ///< directions in the normal plane of the boundary curve
  double radius_cap = 0;                ///< largest medial ball searched (<= 0: half the bounding-box diagonal);
                                        ///< numeric lfs is exact where lfs <= radius_cap, else only > radius_cap
  bool force_numeric = false;          ///< use the numeric truth even where a closed form exists
  std::uint64_t seed = 0x6c66732d74727574ULL;
};

class LfsTruth {
 public:
  /// Throws Error(invalid_argument) for impossible shape parameters.
  explicit LfsTruth(const ShapeParams& shape, const LfsTruthOptions& options = {});

  /// lfs at the surface point x (x must lie on the surface: project with closest_point first).
  /// Closed form when available and not forced numeric; else numeric().
  [[nodiscard]] double operator()(const Eigen::Vector3d& x) const;
  /// lfs for many surface points (parallel; output order = input order).
  [[nodiscard]] std::vector<double> evaluate(const PointView& points) const;

  [[nodiscard]] bool uses_closed_form() const;
  [[nodiscard]] bool has_numeric() const;
  /// Numeric parts (throw Error(invalid_argument) when !has_numeric()). +inf when the set is empty
  /// (e.g. the flat disk has no medial axis of its own; closed surfaces have no boundary term).
  [[nodiscard]] double numeric(const Eigen::Vector3d& x) const;
  [[nodiscard]] double numeric_interior(const Eigen::Vector3d& x) const;
  [[nodiscard]] double numeric_boundary(const Eigen::Vector3d& x) const;
  /// Distance from the boundary point y to the medial axis of the boundary curve, numerically.
  [[nodiscard]] double numeric_boundary_medial_distance(const Eigen::Vector3d& y) const;
  [[nodiscard]] std::size_t medial_sample_count() const;
  [[nodiscard]] const ShapeParams& shape() const;

 private:
  struct Impl;
  std::shared_ptr<const Impl> impl_;
};

}  // namespace lfsrecon
