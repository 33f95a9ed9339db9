// All-k-nearest-neighbours: the result type shared by every kNN method and their common contract.
//
// Contract (every method returns exactly the same bytes for the same input and any thread count):
//  * For each point i, the k nearest other points j != i, sorted by squared Euclidean distance
//    (computed in double as dx*dx + dy*dy + dz*dz from the coordinates widened to double), ties
//    broken by the smaller index j.
//  * Exactly coincident points are ordinary neighbours at distance 0 (self is excluded by index,
//    not by distance).
//  * When k >= n, each row holds the n-1 other points followed by invalid_index / +inf padding.
//  * n < 2: every row is padding. k == 0: empty arrays.
//  * Non-finite coordinates are the caller's to remove first (the readers do): a method throws
//    Error(invalid_argument) when it meets one.
#pragma once
#include <cstddef>
#include <span>
#include <vector>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/core/types.hpp"

namespace lfsrecon {

struct KnnResult {
  std::size_t k = 0;                ///< neighbours per point (row width)
  std::vector<index_t> indices;     ///< n * k, row i = neighbours of point i, nearest first
  std::vector<double> dist2;        ///< n * k, squared distances matching `indices`

  [[nodiscard]] std::size_t size() const noexcept { return k == 0 ? 0 : indices.size() / k; }
  [[nodiscard]] std::span<const index_t> neighbours(std::size_t i) const noexcept {
    return {indices.data() + i * k, k};
  }
  [[nodiscard]] std::span<const double> distances2(std::size_t i) const noexcept {
    return {dist2.data() + i * k, k};
  }
};

enum class KnnMethod { wspd, kdtree };

struct KnnOptions {
  std::size_t k = 16;
  KnnMethod method = KnnMethod::wspd;
};

/// Dispatches to knn_wspd or knn_kdtree. Throws Error(invalid_argument) on non-finite input.
KnnResult all_knn(const PointView& points, const KnnOptions& options);

}  // namespace lfsrecon
