// All-kNN with a nanoflann 1.4.3 kd-tree: the baseline and oracle for knn_wspd.
//
// Contract: exactly that of lfsrecon/knn/knn.hpp. nanoflann's L2_Simple_Adaptor over double
// coordinates computes ((0 + dx²) + dy²) + dz², bit-identical to the contract's distance. nanoflann
// returns an arbitrary subset among equal distances, so each query asks for k+2 points (self
// and one spare) and is accepted only when the spare is farther than the k-th by more than the
// pruning rounding error; otherwise a radius query (inflated radius, then filtered to <= the k-th
// distance) collects every tie and the row is sorted by (dist2, index).
// Complexity: O(n log n) build (sequential in 1.4.3) + n queries of O(log n + k) expected.
// Queries run with tbb::parallel_for in the caller's arena; results identical for any thread count.
// morton_order: sort the points by spatial_order (Morton code over their bounding cube), build the
// tree on the sorted double copy (24 B/point + 4 B/point for the order; spatial_order's 16 while
// it sorts) and query in that order, which makes consecutive queries touch the same tree nodes
// (the strongest nanoflann baseline).
#pragma once
#include <cstddef>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/knn/knn.hpp"

namespace lfsrecon {

struct KnnKdtreeOptions {
  std::size_t k = 16;
  std::size_t leaf_max_size = 16;  ///< nanoflann leaf size (10-32 is the useful range)
  bool morton_order = true;        ///< false: tree over the view itself, queries in input order
};

/// Throws Error(invalid_argument) on a non-finite point (naming its index) or leaf_max_size == 0.
KnnResult knn_kdtree(const PointView& points, const KnnKdtreeOptions& options);

}  // namespace lfsrecon
