// Fair split tree with bucket leaves and the near (non-separated) leaf pairs of its well-separated
// pair decomposition (Callahan & Kosaraju, JACM 1995) — the spatial structure behind knn_wspd,
// exposed in lfsrecon::detail so that later stages can reuse the leaf order and the near pairs.
//
// Tree: every node keeps the tight box of its points and is split at the midpoint of the box's
// longest side. A node with fewer than 2*min_leaf points, or whose points all coincide (box of zero
// extent: no split can separate them), is a leaf. When the midpoint leaves a side with fewer than
// min_leaf points the cut is moved (selection along the split axis) so that both children keep at
// least min_leaf points: every leaf holds >= min_leaf points whenever n >= min_leaf.
// The coordinates are copied into SoA arrays in leaf order; perm maps leaf order -> input index.
// Leaves of coincident points are ordered by input index (their coordinates are all equal).
//
// Near pairs: FindPairs over the tree with the box form of the separation test
//   boxdist2(A, B) > (s/2)^2 * max(diam2(A), diam2(B)),    s >= 2,
// where boxdist2 is the squared distance between the boxes and diam2 a box's squared diagonal,
// both computed in double in the same operation order as point distances. Rounding is monotone,
// so for p in A, q in B and any x in A the computed distances satisfy d(p,q) >= boxdist2 >
// diam2(A) >= d(p,x): every point of A is strictly closer to p than q. With >= k+1 points in
// every node (min_leaf >= k+1), a separated pair can never hold a k-nearest neighbour, so the k
// nearest neighbours of p lie in p's leaf or in a leaf paired with it without separation.
//
// Complexity: build O(n log n) work (O(n) per level of a depth-O(log n) tree for reasonable
// inputs; midpoint splits can be deeper on very skewed clusters), near pairs O(n/min_leaf * s^3)
// pairs. Parallel with oneTBB (parallel_invoke above parallel_cutoff points); the output does not
// depend on the thread count. Functions are reentrant; the returned structures are immutable data.
#pragma once
#include <algorithm>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/core/types.hpp"

namespace lfsrecon::detail {

struct FstNode {
  double lo[3] = {0, 0, 0};  ///< tight box of the node's points
  double hi[3] = {0, 0, 0};
  index_t begin = 0;         ///< point range [begin, end) in leaf order
  index_t end = 0;
  index_t left = invalid_index;   ///< child node ids; invalid_index for a leaf
  index_t right = invalid_index;  ///< for a leaf: its leaf id
  [[nodiscard]] bool is_leaf() const noexcept { return left == invalid_index; }
  [[nodiscard]] index_t size() const noexcept { return end - begin; }
};

struct FairSplitTree {
  std::vector<double> x, y, z;     ///< coordinates in leaf order (widened to double)
  std::vector<index_t> perm;       ///< leaf-order position -> input index
  std::vector<FstNode> nodes;      ///< nodes[0] is the root; unused slots have begin == end
  std::vector<index_t> leaves;     ///< leaf id -> node id, in point order
  std::size_t min_leaf = 1;        ///< the min_leaf the tree was built with
  std::size_t max_leaf_size = 0;   ///< largest leaf (coincident clusters may exceed 2*min_leaf)
  [[nodiscard]] std::size_t size() const noexcept { return perm.size(); }
};

struct FairSplitTreeOptions {
  std::size_t min_leaf = 1;               ///< >= 1; knn_wspd uses >= k + 1 (see its leaf_size option)
  std::size_t parallel_cutoff = 16384;    ///< subtrees smaller than this are built sequentially
};

/// Builds the tree. Throws Error(invalid_argument) naming the first point with a non-finite
/// coordinate, or when min_leaf == 0 or the point count does not fit index_t.
FairSplitTree build_fair_split_tree(const PointView& points, const FairSplitTreeOptions& options);

/// Near leaf pairs as CSR over leaf ids: the partners of leaf a are
/// partners[offsets[a] .. offsets[a+1]), sorted by (floor_to_float of the box distance to a, leaf id).
/// Symmetric.
struct NearPairs {
  std::vector<index_t> offsets;   ///< leaves + 1 entries
  std::vector<index_t> partners;
};

/// Squared distance between two nodes' boxes (0 if they overlap), computed as (gx²+gy²)+gz².
/// Inline: the pair search and the kNN kernel call it in their inner loops.
[[nodiscard]] inline double box_distance2(const FstNode& a, const FstNode& b) noexcept {
  double g[3];
  for (int d = 0; d < 3; ++d) {
    g[d] = std::max(std::max(b.lo[d] - a.hi[d], a.lo[d] - b.hi[d]), 0.0);  // branch-free gap
  }
  return g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
}

/// d >= 0 rounded down to a float. The near pairs' rows are sorted by the box distance so rounded
/// (its bits, with the leaf id in the low word: one 64-bit integer per entry sorts faster than a
/// (double, id) pair). Never above d and monotone, so a kernel that stops at the first partner
/// whose rounded box distance exceeds its bound never cuts a partner within reach. (A rounded-up
/// f > d >= 0 is positive, so the next float below it is one bit pattern lower.)
[[nodiscard]] inline float floor_to_float(double d) noexcept {
  const float f = static_cast<float>(d);
  return static_cast<double>(f) > d ? std::bit_cast<float>(std::bit_cast<std::uint32_t>(f) - 1u) : f;
}

/// Throws Error(invalid_argument) when separation < 2 or is not finite (the kNN argument needs s >= 2).
/// Memory beside the tree: the rows (8 bytes per pair) plus, while the CSR is built, a pair buffer
/// in `borrowed` (memory the caller overwrites afterwards anyway: knn_wspd lends its distance
/// output; its contents are garbage on return) and then of at most `buffer_bytes_per_point` per
/// point of the tree; past that the first traversal only counts and a second one fills the rows.
/// The result is the same either way. Time: one FindPairs traversal (two past the buffers),
/// O(pairs log) sorting of the rows.
NearPairs near_leaf_pairs(const FairSplitTree& tree, double separation = 2.0,
                          std::size_t parallel_cutoff = 16384, double buffer_bytes_per_point = 10.0,
                          std::span<double> borrowed = {});

}  // namespace lfsrecon::detail
