// spatial_order (contract in lfsrecon/core/spatial_order.hpp): one parallel pass for the bounding
// cube, one for the codes, a parallel sort of (code, index) pairs; then, sequentially, the runs of
// equal codes (rare: a cell is 2^-21 of the cube's side, unless a far outlier stretched the cube).
#include "lfsrecon/core/spatial_order.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>

#include "memory_layout.hpp"

namespace lfsrecon {
namespace {

using Keyed = std::pair<std::uint64_t, index_t>;
constexpr std::uint64_t kNonFinite = ~std::uint64_t{0};  // above every code (codes use 63 bits)
// A run of equal codes longer than this is re-coded over its own bounding cube.
constexpr std::size_t kRefineRun = 32;
// Each level shrinks the cube by >= 2^21 per axis, so a few levels span any double range; the
// bound only guards the recursion.
constexpr int kMaxRefineDepth = 64;

bool finite_point(const Eigen::Vector3d& p) { return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]); }

// Morton code of p over the cube [lo, lo + 2 half] (21 bits per axis). Half-extents throughout, so
// that points near +-DBL_MAX do not overflow the differences, and a division instead of a
// precomputed scale, which would overflow for a subnormal extent.
std::uint64_t morton_code(const Eigen::Vector3d& p, const detail::Box3& box, double half) {
  std::uint64_t code = 0;
  for (int d = 0; d < 3; ++d) {
    const double t = half > 0 ? std::clamp((0.5 * p[d] - 0.5 * box.lo[d]) / half * 2097151.0, 0.0, 2097151.0) : 0.0;
    code |= detail::spread21(static_cast<std::uint64_t>(t)) << d;
  }
  return code;
}

// One scale for all axes (a cube), so that a step along the curve is about as long on every axis.
double half_extent(const detail::Box3& box) {
  double half = 0;
  for (int d = 0; d < 3; ++d)
    if (box.hi[d] >= box.lo[d]) half = std::max(half, 0.5 * box.hi[d] - 0.5 * box.lo[d]);
  return half;
}

// Orders the runs of equal finite codes in keyed[b, e) (sorted by (code, index)). A long run is a
// cell of the cube holding many points: a cluster far smaller than the cube, as when one far
// outlier stretches it (a cloud 1e7 times smaller than the cube shares a few codes). Ordering it
// by coordinates would lose the locality the order is for, so it is re-coded over its own cube,
// recursively; short runs, and runs of identical points, are ordered by (x, y, z), then index.
void order_runs(const PointView& points, std::vector<Keyed>& keyed, std::size_t b, std::size_t e, int depth) {
  auto coordinate_less = [&](const Keyed& x, const Keyed& y) {
    const Eigen::Vector3d px = points.point(x.second), py = points.point(y.second);
    for (int d = 0; d < 3; ++d)
      if (px[d] != py[d]) return px[d] < py[d];
    return false;
  };
  for (std::size_t r = b; r < e;) {
    std::size_t t = r + 1;
    while (t < e && keyed[t].first == keyed[r].first) ++t;
    if (t - r > 1 && keyed[r].first != kNonFinite) {
      detail::Box3 box;
      if (t - r > kRefineRun && depth < kMaxRefineDepth)
        for (std::size_t i = r; i < t; ++i) {
          const Eigen::Vector3d p = points.point(keyed[i].second);
          box.grow(p[0], p[1], p[2]);
        }
      const double half = t - r > kRefineRun && depth < kMaxRefineDepth ? half_extent(box) : 0.0;
      if (half > 0) {
        for (std::size_t i = r; i < t; ++i) keyed[i].first = morton_code(points.point(keyed[i].second), box, half);
        // (code, index) pairs are distinct, so any sort gives the same order.
        if (t - r > 65536) tbb::parallel_sort(keyed.begin() + static_cast<std::ptrdiff_t>(r), keyed.begin() + static_cast<std::ptrdiff_t>(t));
        else std::sort(keyed.begin() + static_cast<std::ptrdiff_t>(r), keyed.begin() + static_cast<std::ptrdiff_t>(t));
        order_runs(points, keyed, r, t, depth + 1);
      } else {
        std::stable_sort(keyed.begin() + static_cast<std::ptrdiff_t>(r), keyed.begin() + static_cast<std::ptrdiff_t>(t),
                         coordinate_less);
      }
    }
    r = t;
  }
}

}  // namespace

std::vector<index_t> spatial_order(const PointView& points) {
  const std::size_t n = points.size();
  if (n >= static_cast<std::size_t>(invalid_index))
    throw Error(ErrorCode::invalid_argument, "spatial_order: " + std::to_string(n) + " points exceed the 32-bit index range");
  const detail::Box3 box = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, 16384), detail::Box3{},
      [&](const tbb::blocked_range<std::size_t>& r, detail::Box3 b) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) {
          const Eigen::Vector3d p = points.point(i);
          if (finite_point(p)) b.grow(p[0], p[1], p[2]);
        }
        return b;
      },
      [](detail::Box3 a, const detail::Box3& b) {
        a.merge(b);
        return a;
      });
  const double half = half_extent(box);
  std::vector<Keyed> keyed(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const Eigen::Vector3d p = points.point(i);
      keyed[i] = {finite_point(p) ? morton_code(p, box, half) : kNonFinite, static_cast<index_t>(i)};
    }
  });
  tbb::parallel_sort(keyed.begin(), keyed.end());
  order_runs(points, keyed, 0, n, 0);
  std::vector<index_t> order(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) order[i] = keyed[i].second;
  });
  return order;
}

}  // namespace lfsrecon
