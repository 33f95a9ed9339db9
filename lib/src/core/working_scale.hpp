// Internal helper shared by the entry points that compute with squared distances (kNN, cleaning,
// φ, the neighbourhood graph, the whole reconstruction): at a spacing beyond ~1e150 squared
// distances overflow to inf (every neighbour then ties with every other and the order is by
// index: wrong neighbours, silently), below ~1e-150 they underflow to 0 (every point a duplicate
// of its neighbours). Such inputs are processed as a
// copy scaled by a power of two, which is exact - every result is the unscaled one's up to the
// exponent - but for coordinates far below the sample's resolution (under 2^(e-1074) when
// scaling down by 2^e: they flush to subnormals or 0). Header-only, no state; not installed.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"  // splitmix64

namespace lfsrecon::detail {

/// The exponent e that brings the points' robust extent - the largest over the axes of the spread
/// between the 10% and 90% quantiles of a subsample of about 4096 points, or the whole bounding
/// box where that spread is 0 - into [2^-1, 1) when that extent lies outside [2^-32, 2^32], else 0
/// (no scaling). Robust, so that one far outlier (a sphere at 1 with a point at 1e200) does not
/// scale the sample's spacing into underflow; bounded so that no scaled coordinate exceeds 2^1000.
/// The subsample is the points whose coordinate hash falls below a threshold, so it (and e, and
/// every result that depends on the scaled bits) is the same in any input order. Half extents,
/// since hi - lo itself may overflow. Non-finite coordinates are skipped. Deterministic; O(n)
/// parallel.
[[nodiscard]] inline int working_scale_exponent(const PointView& points) {
  struct Scan {
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    std::vector<double> picked;  // xyz of the subsample, in no particular order
  };
  const std::size_t n = points.size();
  constexpr std::size_t kSample = 4096;
  // Selection threshold on a 64-bit hash: about kSample of n points.
  const std::uint64_t threshold =
      n <= kSample ? ~std::uint64_t{0} : static_cast<std::uint64_t>(18446744073709551615.0 * (static_cast<double>(kSample) / static_cast<double>(n)));
  auto bits = [](double v) {
    if (v == 0) v = 0;  // -0.0 as +0.0
    std::uint64_t u;
    std::memcpy(&u, &v, sizeof u);
    return u;
  };
  const Scan scan = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, 1 << 16), Scan{},
      [&](const tbb::blocked_range<std::size_t>& r, Scan acc) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          const double x = points.coord(i, 0), y = points.coord(i, 1), z = points.coord(i, 2);
          if (!(std::isfinite(x) && std::isfinite(y) && std::isfinite(z))) continue;
          const double c[3] = {x, y, z};
          for (int d = 0; d < 3; ++d) acc.lo[d] = std::min(acc.lo[d], c[d]), acc.hi[d] = std::max(acc.hi[d], c[d]);
          if (splitmix64(bits(x) ^ splitmix64(bits(y) ^ splitmix64(bits(z)))) <= threshold)
            acc.picked.insert(acc.picked.end(), {x, y, z});
        }
        return acc;
      },
      [](Scan a, const Scan& b) {
        for (int d = 0; d < 3; ++d) a.lo[d] = std::min(a.lo[d], b.lo[d]), a.hi[d] = std::max(a.hi[d], b.hi[d]);
        a.picked.insert(a.picked.end(), b.picked.begin(), b.picked.end());
        return a;
      });
  double half = 0, max_abs = 0;
  for (int d = 0; d < 3; ++d)
    if (scan.hi[d] >= scan.lo[d]) {
      half = std::max(half, 0.5 * scan.hi[d] - 0.5 * scan.lo[d]);
      max_abs = std::max({max_abs, std::fabs(scan.lo[d]), std::fabs(scan.hi[d])});
    }
  if (!(half > 0) || !std::isfinite(half)) return 0;
  const std::size_t m = scan.picked.size() / 3;
  double robust_half = 0;
  std::vector<double> c(m);
  for (int d = 0; d < 3 && m > 0; ++d) {
    for (std::size_t j = 0; j < m; ++j) c[j] = scan.picked[3 * j + static_cast<std::size_t>(d)];
    std::sort(c.begin(), c.end());  // the multiset is order-independent, so are its quantiles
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

/// The rows of `knn` with their squared distances recomputed on the scaled points `xyz` (the
/// given ones may have overflowed to inf or underflowed to 0; absent entries keep theirs).
[[nodiscard]] inline KnnResult rescaled_knn(const KnnResult& knn, const std::vector<double>& xyz) {
  KnnResult r;
  r.k = knn.k;
  r.indices = knn.indices;
  r.dist2 = knn.dist2;
  const std::size_t n = xyz.size() / 3;
  for (std::size_t i = 0; i < n && knn.k > 0; ++i)
    for (std::size_t j = 0; j < knn.k; ++j) {
      const index_t q = knn.indices[i * knn.k + j];
      if (q == invalid_index || q >= n) continue;
      const double dx = xyz[3 * i] - xyz[3 * q], dy = xyz[3 * i + 1] - xyz[3 * q + 1], dz = xyz[3 * i + 2] - xyz[3 * q + 2];
      r.dist2[i * knn.k + j] = dx * dx + dy * dy + dz * dz;
    }
  return r;
}

}  // namespace lfsrecon::detail
