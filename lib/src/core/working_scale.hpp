// Internal helper shared by the entry points that compute with squared distances (kNN, the whole
// reconstruction): at a spacing beyond ~1e150 squared distances overflow to inf (every neighbour
// then ties with every other and the order is by index: wrong neighbours, silently), below ~1e-150
// they underflow to 0 (every point a duplicate of its neighbours). Such inputs are processed as a
// copy scaled by a power of two, which is exact: every result is the unscaled one's up to the
// exponent. Header-only, no state; not installed.
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include "lfsrecon/core/point_view.hpp"

namespace lfsrecon::detail {

/// The exponent e that brings the points' robust extent - the largest over the axes of the spread
/// between the 10% and 90% quantiles of a fixed subsample of up to 4097 points, or the whole
/// bounding box where that spread is 0 - into [2^-1, 1) when that extent lies outside
/// [2^-32, 2^32], else 0 (no scaling). Robust, so that one far outlier (a sphere at 1 with a point
/// at 1e200) does not scale the sample's spacing into underflow; bounded so that no scaled
/// coordinate exceeds 2^1000. Half extents, since hi - lo itself may overflow. Non-finite
/// coordinates are skipped. Deterministic; O(n) parallel for the box, O(1) memory.
[[nodiscard]] inline int working_scale_exponent(const PointView& points) {
  struct Box {
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  };
  const std::size_t n = points.size();
  auto finite = [&](std::size_t i) {
    return std::isfinite(points.coord(i, 0)) && std::isfinite(points.coord(i, 1)) && std::isfinite(points.coord(i, 2));
  };
  // min and max are exact, so the parallel reduction is deterministic.
  const Box box = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, 1 << 16), Box{},
      [&](const tbb::blocked_range<std::size_t>& r, Box b) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          if (!finite(i)) continue;
          for (int d = 0; d < 3; ++d) b.lo[d] = std::min(b.lo[d], points.coord(i, d)), b.hi[d] = std::max(b.hi[d], points.coord(i, d));
        }
        return b;
      },
      [](Box a, const Box& b) {
        for (int d = 0; d < 3; ++d) a.lo[d] = std::min(a.lo[d], b.lo[d]), a.hi[d] = std::max(a.hi[d], b.hi[d]);
        return a;
      });
  double half = 0, max_abs = 0;
  for (int d = 0; d < 3; ++d)
    if (box.hi[d] >= box.lo[d]) {
      half = std::max(half, 0.5 * box.hi[d] - 0.5 * box.lo[d]);
      max_abs = std::max({max_abs, std::fabs(box.lo[d]), std::fabs(box.hi[d])});
    }
  if (!(half > 0) || !std::isfinite(half)) return 0;
  constexpr std::size_t kSample = 4097;
  std::array<double, kSample> c{};
  double robust_half = 0;
  for (int d = 0; d < 3; ++d) {
    std::size_t m = 0;
    const std::size_t picks = std::min(n, kSample);
    for (std::size_t j = 0; j < picks; ++j) {
      const std::size_t i = picks == 1 ? 0 : j * (n - 1) / (picks - 1);
      if (finite(i)) c[m++] = points.coord(i, d);
    }
    if (m == 0) continue;
    std::sort(c.begin(), c.begin() + static_cast<std::ptrdiff_t>(m));
    robust_half = std::max(robust_half, 0.5 * c[(9 * (m - 1)) / 10] - 0.5 * c[(m - 1) / 10]);
  }
  if (robust_half > 0) half = robust_half;
  int e = std::ilogb(half) + 2;  // extent 2 * half in [2^(e-1), 2^e)
  if (e >= -32 && e <= 32) return 0;
  if (max_abs > 0) e = std::max(e, std::ilogb(max_abs) - 1000);
  return e;
}

/// xyz of the points times 2^-e, as doubles (non-finite coordinates stay non-finite).
[[nodiscard]] inline std::vector<double> scaled_copy(const PointView& points, int e) {
  std::vector<double> xyz(3 * points.size());
  for (std::size_t i = 0; i < points.size(); ++i)
    for (int d = 0; d < 3; ++d) xyz[3 * i + static_cast<std::size_t>(d)] = std::ldexp(points.coord(i, d), -e);
  return xyz;
}

}  // namespace lfsrecon::detail
