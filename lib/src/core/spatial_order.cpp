// spatial_order (contract in lfsrecon/core/spatial_order.hpp): one parallel pass for the bounding
// cube, one for the codes, a parallel sort of (code, index) pairs; the coordinate tie-break runs
// only inside runs of equal codes (rare: a cell is 2^-21 of the cube's side).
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

struct Bounds {
  double lo[3] = {std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
                  std::numeric_limits<double>::infinity()};
  double hi[3] = {-std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
                  -std::numeric_limits<double>::infinity()};
};

bool finite_point(const Eigen::Vector3d& p) { return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]); }

}  // namespace

std::vector<index_t> spatial_order(const PointView& points) {
  const std::size_t n = points.size();
  if (n >= static_cast<std::size_t>(invalid_index))
    throw Error(ErrorCode::invalid_argument, "spatial_order: " + std::to_string(n) + " points exceed the 32-bit index range");
  // min / max are exact, so the reduction's order does not matter.
  const Bounds box = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, 16384), Bounds{},
      [&](const tbb::blocked_range<std::size_t>& r, Bounds b) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) {
          const Eigen::Vector3d p = points.point(i);
          if (!finite_point(p)) continue;
          for (int d = 0; d < 3; ++d) b.lo[d] = std::min(b.lo[d], p[d]), b.hi[d] = std::max(b.hi[d], p[d]);
        }
        return b;
      },
      [](Bounds a, const Bounds& b) {
        for (int d = 0; d < 3; ++d) a.lo[d] = std::min(a.lo[d], b.lo[d]), a.hi[d] = std::max(a.hi[d], b.hi[d]);
        return a;
      });
  // One scale for all axes (a cube), so that a step along the curve is about as long on every
  // axis. Half-extents throughout, so that points near +-DBL_MAX do not overflow the differences,
  // and a division instead of a precomputed scale, which would overflow for a subnormal extent.
  double half = 0;
  for (int d = 0; d < 3; ++d)
    if (box.hi[d] >= box.lo[d]) half = std::max(half, 0.5 * box.hi[d] - 0.5 * box.lo[d]);
  constexpr std::uint64_t kNonFinite = ~std::uint64_t{0};  // above every code (codes use 63 bits)
  std::vector<std::pair<std::uint64_t, index_t>> keyed(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const Eigen::Vector3d p = points.point(i);
      std::uint64_t code = kNonFinite;
      if (finite_point(p)) {
        code = 0;
        for (int d = 0; d < 3; ++d) {
          const double t = half > 0 ? std::clamp((0.5 * p[d] - 0.5 * box.lo[d]) / half * 2097151.0, 0.0, 2097151.0) : 0.0;
          code |= detail::spread21(static_cast<std::uint64_t>(t)) << d;
        }
      }
      keyed[i] = {code, static_cast<index_t>(i)};
    }
  });
  tbb::parallel_sort(keyed.begin(), keyed.end());
  // Runs of one finite code: by coordinates, then index (the pairs' order already gives the index).
  auto coordinate_less = [&](const std::pair<std::uint64_t, index_t>& a, const std::pair<std::uint64_t, index_t>& b) {
    const Eigen::Vector3d pa = points.point(a.second), pb = points.point(b.second);
    for (int d = 0; d < 3; ++d)
      if (pa[d] != pb[d]) return pa[d] < pb[d];
    return false;
  };
  for (std::size_t b = 0; b < n;) {
    std::size_t e = b + 1;
    while (e < n && keyed[e].first == keyed[b].first) ++e;
    if (e - b > 1 && keyed[b].first != kNonFinite) std::stable_sort(keyed.begin() + b, keyed.begin() + e, coordinate_less);
    b = e;
  }
  std::vector<index_t> order(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) order[i] = keyed[i].second;
  });
  return order;
}

}  // namespace lfsrecon
