// Internal helpers of the sample stage: a reproducible random generator (splitmix64 + xoshiro256**,
// own Gaussian: identical bytes on every platform and standard library), per-shape parametrisations
// (charts with first derivatives and unit normals), boundary-curve descriptions, and a small
// nanoflann wrapper with its own result set (so no nanoflann result-set template is shared with
// other translation units). Everything here is pure or const after construction: thread-safe.
#pragma once
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include <nanoflann.hpp>

#include "lfsrecon/core/types.hpp"
#include "lfsrecon/sample/surface.hpp"

namespace lfsrecon::detail::sample {

inline constexpr double pi = 3.14159265358979323846;
inline constexpr double inf = std::numeric_limits<double>::infinity();

// ---------------------------------------------------------------- random numbers
inline std::uint64_t splitmix64(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
inline std::uint64_t hash64(std::uint64_t a, std::uint64_t b) {
  std::uint64_t s = a * 0xd1342543de82ef95ULL + b;
  std::uint64_t h = splitmix64(s);
  return splitmix64(h);
}

/// xoshiro256** seeded through splitmix64; uniform() has 53 random bits in [0, 1).
class Rng {
 public:
  explicit Rng(std::uint64_t seed) {
    for (auto& w : s_) w = splitmix64(seed);
  }
  std::uint64_t next() {
    const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
  }
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  /// Standard normal by the Marsaglia polar method (only sqrt and log: reproducible).
  double normal() {
    for (;;) {
      const double u = 2 * uniform() - 1, v = 2 * uniform() - 1;
      const double q = u * u + v * v;
      if (q > 0 && q < 1) return u * std::sqrt(-2 * std::log(q) / q);
    }
  }

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  std::array<std::uint64_t, 4> s_{};
};

// ---------------------------------------------------------------- parametrisations
/// Parameter domains (u in [u0, u1], v in [v0, v1), v periodic except where noted):
///   sphere, ellipsoid  u = polar angle theta in [0, pi], v = azimuth phi
///   hemisphere         u = theta in [0, pi/2]
///   torus              u = tube angle theta in [0, 2 pi) (periodic), v = phi
///   disk, annulus      u = rho in [0, a] / [b, a], v = phi
///   cylinder           u = z in [0, b], v = phi
///   moebius            u = s in [-b, b], v = phi; X(s, phi + 2 pi) = X(-s, phi)
///   saddle             u = rho in [0, a], v = phi
struct Chart {
  Eigen::Vector3d x, xu, xv, n;  // n: unit normal (outward / +z convention; Möbius: xu x xv order)
};
Chart chart(const ShapeParams& p, double u, double v);
void u_range(const ShapeParams& p, double& u0, double& u1);
bool u_periodic(Shape s);

/// Area-uniform sample of the parameters (exact area measure: inverse CDF or rejection).
void sample_uv(const ShapeParams& p, Rng& rng, double& u, double& v);

/// Boundary loops: loop i is the curve u = u_b, v in [v0, v1) (Möbius: v in [0, 4 pi)), with the
/// outward conormal = sign * (component of xu orthogonal to the curve tangent).
struct BoundaryLoop {
  double u_b = 0, sign = 1, v0 = 0, v1 = 2 * pi;
};
std::vector<BoundaryLoop> boundary_loops(const ShapeParams& p);
/// Point, unit tangent, outward unit conormal, unit normal of loop l at parameter v.
void boundary_frame(const ShapeParams& p, const BoundaryLoop& l, double v, Eigen::Vector3d& x,
                    Eigen::Vector3d& tangent, Eigen::Vector3d& conormal, Eigen::Vector3d& normal);

/// Parameters of the surface point nearest to x (as closest_point, but returns (u, v)).
void closest_uv(const ShapeParams& p, const Eigen::Vector3d& x, double& u, double& v);

/// Closed-form lfs where it exists (NaN otherwise): see TRUTH.md.
double lfs_closed_form(const ShapeParams& p, const Eigen::Vector3d& x);

/// Euclidean distance from x to the boundary curve(s) (inf for closed surfaces).
double distance_to_boundary(const ShapeParams& p, const Eigen::Vector3d& x);
/// A cheap lower bound of distance_to_boundary for points x on the surface (saddle: a - rho;
/// Möbius: w - distance to the centre circle, since every boundary point is at distance exactly w
/// from that circle and distance to a set is 1-Lipschitz); equals the distance for the others.
double boundary_distance_lower_bound(const ShapeParams& p, const Eigen::Vector3d& x);

// ---------------------------------------------------------------- kd-tree
struct FlatCloud {
  std::vector<double> xyz;
  [[nodiscard]] std::size_t kdtree_get_point_count() const { return xyz.size() / 3; }
  [[nodiscard]] double kdtree_get_pt(std::size_t i, std::size_t d) const { return xyz[3 * i + d]; }
  template <class B>
  bool kdtree_get_bbox(B&) const {
    return false;
  }
};

/// The K best (squared distance, index) pairs, ties by lower index: deterministic.
template <int K>
struct KBest {
  std::array<double, K> d;
  std::array<index_t, K> id;
  int count = 0;
  KBest() {
    d.fill(inf);
    id.fill(invalid_index);
  }
  [[nodiscard]] double worstDist() const { return d[K - 1]; }
  [[nodiscard]] bool full() const { return count == K; }
  [[nodiscard]] std::size_t size() const { return static_cast<std::size_t>(count); }
  bool addPoint(double dist, index_t index) {
    int i = K - 1;
    if (dist > d[i] || (dist == d[i] && index > id[i])) return true;
    while (i > 0 && (d[i - 1] > dist || (d[i - 1] == dist && id[i - 1] > index))) {
      d[i] = d[i - 1];
      id[i] = id[i - 1];
      --i;
    }
    d[i] = dist;
    id[i] = index;
    if (count < K) ++count;
    return true;
  }
};

class KdTree {
 public:
  using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, FlatCloud>, FlatCloud, 3, index_t>;
  explicit KdTree(std::vector<double> xyz) : cloud_{std::move(xyz)} {
    if (cloud_.kdtree_get_point_count() > 0)
      tree_ = std::make_unique<Tree>(3, cloud_, nanoflann::KDTreeSingleIndexAdaptorParams(16));
  }
  [[nodiscard]] std::size_t size() const { return cloud_.kdtree_get_point_count(); }
  [[nodiscard]] Eigen::Vector3d point(std::size_t i) const {
    return {cloud_.xyz[3 * i], cloud_.xyz[3 * i + 1], cloud_.xyz[3 * i + 2]};
  }
  template <int K>
  [[nodiscard]] KBest<K> nearest(const Eigen::Vector3d& q) const {
    KBest<K> r;
    if (tree_) tree_->findNeighbors(r, q.data(), nanoflann::SearchParams());
    return r;
  }
  /// All points within distance `radius` (unsorted order is the tree's: callers must not depend on it).
  void within(const Eigen::Vector3d& q, double radius, std::vector<std::pair<index_t, double>>& out) const {
    out.clear();
    if (tree_) tree_->radiusSearch(q.data(), radius * radius, out, nanoflann::SearchParams(32, 0, false));
  }

 private:
  FlatCloud cloud_;
  std::unique_ptr<Tree> tree_;
};

}  // namespace lfsrecon::detail::sample
