// Helpers shared by the kNN methods (internal to lib/src/knn): input validation, result
// allocation, the contract's distance and the fixed-size sorted insertion.
// Thread-safety: pure functions; check_finite runs a tbb::parallel_for in the caller's arena.
#pragma once
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>


#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/core/types.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "../core/memory_layout.hpp"

namespace lfsrecon::detail {

inline constexpr double knn_inf = std::numeric_limits<double>::infinity();

/// Calls f(const T* base, stride) with the view's scalar type, so loops read coordinates without a
/// per-coordinate type switch.
template <typename F>
decltype(auto) with_scalar(const PointView& v, F&& f) {
  if (v.scalar_type() == ScalarType::f32) return f(static_cast<const float*>(nullptr));
  return f(static_cast<const double*>(nullptr));
}

template <typename T>
inline double view_coord(const unsigned char* base, std::size_t stride, std::size_t i, int d) noexcept {
  T v;
  std::memcpy(&v, base + i * stride + static_cast<std::size_t>(d) * sizeof(T), sizeof v);
  return static_cast<double>(v);
}

/// Smallest index whose coordinates are not all finite, or invalid_index.
inline std::size_t first_non_finite(const PointView& points) {
  const std::size_t n = points.size();
  std::atomic<std::size_t> first{std::numeric_limits<std::size_t>::max()};
  const auto* base = static_cast<const unsigned char*>(points.data());
  const std::size_t stride = points.stride_bytes();
  with_scalar(points, [&](auto tag) {
    using T = std::remove_cv_t<std::remove_pointer_t<decltype(tag)>>;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        if (!(std::isfinite(view_coord<T>(base, stride, i, 0)) && std::isfinite(view_coord<T>(base, stride, i, 1)) &&
              std::isfinite(view_coord<T>(base, stride, i, 2)))) {
          std::size_t cur = first.load(std::memory_order_relaxed);
          while (i < cur && !first.compare_exchange_weak(cur, i, std::memory_order_relaxed)) {
          }
          return;  // later indices of this chunk cannot be smaller
        }
      }
    });
  });
  return first.load();
}

/// Throws Error(invalid_argument) for the first non-finite point or an oversized input.
inline void check_knn_input(const PointView& points, const char* who) {
  if (points.size() >= static_cast<std::size_t>(invalid_index))
    throw Error(ErrorCode::invalid_argument,
                std::string(who) + ": " + std::to_string(points.size()) + " points exceed the 32-bit index range");
  const std::size_t bad = first_non_finite(points);
  if (bad != std::numeric_limits<std::size_t>::max())
    throw Error(ErrorCode::invalid_argument, std::string(who) + ": point " + std::to_string(bad) +
                                                 " has a non-finite coordinate (expected finite x, y, z)");
}

/// Result arrays of n rows of k, every entry padding (invalid_index / +inf). The arrays are
/// reserved first and advised as transparent-huge-page candidates before the (serial) fill, which
/// cuts the first-touch page faults of the n*k*12-byte output by up to 512x where THP is in
/// "madvise" mode; a refused advice changes nothing.

inline KnnResult make_knn_result(std::size_t n, std::size_t k) {
  KnnResult r;
  r.k = k;
  r.indices.reserve(n * k);
  r.dist2.reserve(n * k);
  advise_huge_pages(r.indices.data(), n * k * sizeof(index_t));
  advise_huge_pages(r.dist2.data(), n * k * sizeof(double));
  r.indices.assign(n * k, invalid_index);
  r.dist2.assign(n * k, knn_inf);
  return r;
}

/// The contract's distance: widened coordinates, (dx*dx + dy*dy) + dz*dz. The callers rely on
/// -ffp-contract=off (no FMA) so that every method and every vector width gives the same bits.
inline double contract_dist2(double ax, double ay, double az, double bx, double by, double bz) noexcept {
  const double dx = ax - bx;
  const double dy = ay - by;
  const double dz = az - bz;
  return dx * dx + dy * dy + dz * dz;
}

/// One slot of a kNN row while it is being built: distance and input index side by side, so a
/// shift during insertion moves one 16-byte value.
struct KnnEntry {
  double d2;
  index_t id;
};

/// (d, id) is strictly better than entry e in the contract's total order.
inline bool knn_better(double d, index_t id, const KnnEntry& e) noexcept {
  return (d < e.d2) | ((d == e.d2) & (id < e.id));  // bitwise: no branch on the rare tie
}

/// Inserts (d, id) into the sorted row[0..count) (count <= k - 1 when the row is growing, count = k - 1
/// to replace the last entry of a full row). Precondition: row[-1] is a sentinel with d2 = -inf and
/// (d, id) is better than the entry it replaces. The sentinel ends both shift loops without a bound
/// check; the strict-distance loop compares one double, equal distances (rare outside lattices) are
/// then ordered by index.
inline void knn_insert_at(KnnEntry* row, std::size_t count, double d, index_t id) noexcept {
  KnnEntry* p = row + count;
  while (p[-1].d2 > d) {
    *p = p[-1];
    --p;
  }
  while (p[-1].d2 == d && p[-1].id > id) {
    *p = p[-1];
    --p;
  }
  *p = KnnEntry{d, id};
}

}  // namespace lfsrecon::detail
