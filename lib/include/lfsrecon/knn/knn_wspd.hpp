// All-kNN from the near pairs of a well-separated pair decomposition over a bucketed fair split
// tree (Callahan & Kosaraju 1995; bucket corollary in /work/shared/design/pipeline.md §4.1).
//
// Contract: exactly that of lfsrecon/knn/knn.hpp (same bytes as knn_kdtree and the brute force).
// Why it is exact: every leaf holds >= k+1 points, so no s-separated pair (s >= 2) can contain a
// k-nearest neighbour (fair_split_tree.hpp gives the rounding-safe argument); each point is
// therefore compared with its own leaf and the leaves paired with it without separation, with
// pruning only by lower bounds computed with monotone rounding (never skips a tie).
// Complexity: O(n log n) build + O(n * (k + near-candidates)) queries; in practice linear.
// Parallel (oneTBB, in the caller's arena); results identical for any thread count.
// Memory beyond the output: SoA double copy + permutation (28 B/point) + tree and pair lists.
#pragma once
#include <cstddef>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/knn/fair_split_tree.hpp"
#include "lfsrecon/knn/knn.hpp"

namespace lfsrecon {

struct KnnWspdOptions {
  std::size_t k = 16;
  double separation = 2.0;             ///< WSPD separation s; must be >= 2 for exactness
  std::size_t leaf_size = 0;           ///< minimum points per leaf: max(k + 1, leaf_size); 0: k + 1 + k/4
  std::size_t parallel_cutoff = 16384; ///< tree/pair recursion runs sequentially below this size
};

/// Throws Error(invalid_argument) on a non-finite point (naming its index) or separation < 2.
KnnResult knn_wspd(const PointView& points, const KnnWspdOptions& options);

namespace detail {
/// Which build of the query kernel runs: `automatic` takes the AVX2 one on an x86-64 CPU that has
/// AVX2, `baseline` always the portable one (SSE2 on x86-64). Both give the same bytes; the choice
/// exists so that tests can compare them on one machine.
enum class KnnKernel { automatic, baseline };

/// The query phase alone, for callers that already hold a tree and its near pairs.
/// Precondition: tree.min_leaf >= k + 1 (or the tree is a single leaf); pairs from near_leaf_pairs
/// with separation >= 2. Throws Error(invalid_argument) when tree.min_leaf < k + 1 with > 1 leaf.
KnnResult knn_from_tree(const FairSplitTree& tree, const NearPairs& pairs, std::size_t k,
                        KnnKernel kernel = KnnKernel::automatic);
}  // namespace detail

}  // namespace lfsrecon
