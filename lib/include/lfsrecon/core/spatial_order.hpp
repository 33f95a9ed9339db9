// A cache-friendly order of the points: along the Morton (Z-order) curve of their bounding cube,
// so that points close in space are mostly close in the order. The stages index their per-point
// arrays by point; on an input in random order (a shuffled or merged scan) every neighbour lookup
// is then a cache miss, and reconstruct works on a copy in this order instead (measured, 1e6-point
// torus, one thread: 10.6 s shuffled against 7.1 s in grid order before it did).
#pragma once
#include <vector>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/core/types.hpp"

namespace lfsrecon {

/// The permutation of [0, n) that sorts the points by the Morton code of their coordinates,
/// quantised to 21 bits per axis over the bounding cube of the finite points. A run of more than
/// 32 equal codes (a cluster far smaller than the cube, e.g. a cloud beside one far outlier) is
/// ordered the same way over its own bounding cube, recursively; the remaining equal codes are
/// ordered by (x, y, z), then by index, so the order depends on the coordinates alone and only
/// exact duplicates keep their input order. Points with a non-finite coordinate come last, in
/// input order. Deterministic for any thread count (parallel, in the caller's arena).
/// Time O(n log n) (a refined run is sorted again: one level per 2^21-fold size step of the
/// clusters), memory 16 bytes per point beside the result.
[[nodiscard]] std::vector<index_t> spatial_order(const PointView& points);

}  // namespace lfsrecon
