// knn_wspd: exact all-kNN from the near leaf pairs of a WSPD (contract in lfsrecon/knn/knn.hpp,
// design in lfsrecon/knn/knn_wspd.hpp). Query phase: one task per leaf; all queries of a leaf share
// its candidate leaves (own leaf, then near partners by increasing box distance). Per query the
// distances to a candidate leaf are computed into a small buffer by a branch-free (vectorisable)
// loop, the candidates within the current k-th distance are compacted without a branch, and only
// those reach the sorted insertion (rows behind a -inf sentinel, so the shift loop has no bound
// check). A partner leaf is skipped for a query when the point-to-box lower bound exceeds that
// query's k-th distance, and for the whole leaf when the box-to-box bound exceeds the largest k-th
// distance of the leaf's queries (rows are sorted by box distance, so the loop stops there). Lower
// bounds use the same operation order as the distance, so with monotone rounding they never exceed
// a computed distance: ties are never pruned. The output rows of a leaf's queries (scattered in
// input order) are prefetched for writing when the leaf starts.
// knn_wspd fills the n*k output with padding in two tasks beside the tree build and the pair
// search, so that this serial, page-faulting pass overlaps parallel work instead of preceding the
// query phase (profile at n = 1e6, k = 16: ~15% of the single-thread time).
// No allocation per point: thread-local scratch (enumerable_thread_specific) sized per leaf.
// Every row is computed from the same candidates in the same order whatever the schedule, so the
// bytes do not depend on the thread count.
#include "lfsrecon/knn/knn_wspd.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include "../core/working_scale.hpp"
#include "knn_internal.hpp"
#include "lfsrecon/core/error.hpp"

namespace lfsrecon {
namespace detail {
namespace {

struct Scratch {
  std::vector<KnnEntry> best;       // m rows of k: the current leaf's queries
  std::vector<double> dist;         // distances from one query to one candidate leaf
  std::vector<std::uint32_t> sel;   // positions in `dist` that may enter the row
};

[[nodiscard]] bool zero_extent(const FstNode& a) noexcept {
  return a.lo[0] == a.hi[0] && a.lo[1] == a.hi[1] && a.lo[2] == a.hi[2];
}

// max(lo - p, p - hi, 0): the same rounded difference as the distance's, without a branch.
[[nodiscard]] inline double axis_gap(double p, double lo, double hi) noexcept {
  return std::max(std::max(lo - p, p - hi), 0.0);
}

// Lower bound of the computed distance from (px,py,pz) to any point of b (monotone rounding).
[[nodiscard]] inline double point_box_dist2(double px, double py, double pz, const FstNode& b) noexcept {
  const double gx = axis_gap(px, b.lo[0], b.hi[0]);
  const double gy = axis_gap(py, b.lo[1], b.hi[1]);
  const double gz = axis_gap(pz, b.lo[2], b.hi[2]);
  return gx * gx + gy * gy + gz * gz;
}

inline void distances(const double* __restrict xs, const double* __restrict ys, const double* __restrict zs,
                      std::size_t len, double qx, double qy, double qz, double* __restrict out) noexcept {
  for (std::size_t j = 0; j < len; ++j) out[j] = contract_dist2(qx, qy, qz, xs[j], ys[j], zs[j]);
}

// Candidates that can enter the row (d <= current k-th) are first compacted into `sel` without a
// branch, so the unpredictable accept/reject decision costs no misprediction; only survivors
// (few once the row has tightened) reach the insertion, which re-checks against the shrinking k-th.
inline void scan(const double* dist, const index_t* ids, std::size_t len, KnnEntry* row, std::size_t k,
                 std::uint32_t* __restrict sel) noexcept {
  double worst = row[k - 1].d2;
  std::size_t count = 0;
  for (std::size_t j = 0; j < len; ++j) {
    sel[count] = static_cast<std::uint32_t>(j);
    count += static_cast<std::size_t>(dist[j] <= worst);
  }
  for (std::size_t t = 0; t < count; ++t) {
    const std::size_t j = sel[t];
    const double d = dist[j];
    if (d <= worst) {
      const index_t id = ids[j];
      if (d < worst || id < row[k - 1].id) {
        knn_insert_at(row, k - 1, d, id);
        worst = row[k - 1].d2;
      }
    }
  }
}

// Requests the cache lines of [p, p + bytes) for writing: the output rows of a leaf's queries are
// scattered over the n*k arrays (input order), so their misses are started before the leaf's work.
inline void prefetch_for_write(const void* p, std::size_t bytes) noexcept {
  const auto* c = static_cast<const char*>(p);
  const auto first = reinterpret_cast<std::uintptr_t>(c) & ~std::uintptr_t{63};
  const auto last = reinterpret_cast<std::uintptr_t>(c + bytes - 1);
  for (std::uintptr_t a = first; a <= last; a += 64) __builtin_prefetch(reinterpret_cast<const void*>(a), 1, 3);
}

void process_leaf(const FairSplitTree& t, const NearPairs& np, std::size_t a, std::size_t k, Scratch& s,
                  index_t* out_idx, double* out_d2) {
  const FstNode& leaf = t.nodes[t.leaves[a]];
  const std::size_t b = leaf.begin, m = leaf.size();
  const double* X = t.x.data();
  const double* Y = t.y.data();
  const double* Z = t.z.data();
  const index_t* P = t.perm.data();
  for (std::size_t q = 0; q < m; ++q) {
    const std::size_t out = static_cast<std::size_t>(P[b + q]) * k;
    prefetch_for_write(out_idx + out, k * sizeof(index_t));
    prefetch_for_write(out_d2 + out, k * sizeof(double));
  }
  // Rows of k entries at stride k + 1, each behind a -inf sentinel (see knn_insert_at).
  const std::size_t rs = k + 1;
  s.best.assign(m * rs, KnnEntry{knn_inf, invalid_index});
  for (std::size_t q = 0; q < m; ++q) s.best[q * rs] = KnnEntry{-knn_inf, 0};
  if (s.dist.size() < t.max_leaf_size) s.dist.resize(t.max_leaf_size), s.sel.resize(t.max_leaf_size);
  double* dist = s.dist.data();
  std::uint32_t* sel = s.sel.data();
  KnnEntry* best = s.best.data() + 1;

  if (zero_extent(leaf) && m > k) {
    // All own-leaf distances are 0 and the leaf is sorted by input index: the best k are the
    // first k other entries.
    for (std::size_t q = 0; q < m; ++q) {
      KnnEntry* row = best + q * rs;
      for (std::size_t j = 0, c = 0; c < k; ++j) {
        if (j == q) continue;
        row[c++] = KnnEntry{0.0, P[b + j]};
      }
    }
  } else {
    for (std::size_t q = 0; q < m; ++q) {
      distances(X + b, Y + b, Z + b, m, X[b + q], Y[b + q], Z[b + q], dist);
      KnnEntry* row = best + q * rs;
      std::size_t filled = 0;
      for (std::size_t j = 0; j < m; ++j) {
        if (j == q) continue;
        const double d = dist[j];
        const index_t id = P[b + j];
        if (filled < k) {
          knn_insert_at(row, filled++, d, id);
        } else if (knn_better(d, id, row[k - 1])) {
          knn_insert_at(row, k - 1, d, id);
        }
      }
    }
  }

  double bound = 0;
  for (std::size_t q = 0; q < m; ++q) bound = std::max(bound, best[q * rs + k - 1].d2);
  for (index_t e = np.offsets[a]; e < np.offsets[a + 1]; ++e) {
    const FstNode& other = t.nodes[t.leaves[np.partners[e]]];
    if (box_distance2(leaf, other) > bound) break;  // rows are sorted by this bound
    const std::size_t ob = other.begin;
    // Coincident partner points sorted by index: only the first k can enter any row.
    const std::size_t len = zero_extent(other) ? std::min<std::size_t>(other.size(), k) : other.size();
    for (std::size_t q = 0; q < m; ++q) {
      KnnEntry* row = best + q * rs;
      const double qx = X[b + q], qy = Y[b + q], qz = Z[b + q];
      if (point_box_dist2(qx, qy, qz, other) > row[k - 1].d2) continue;
      distances(X + ob, Y + ob, Z + ob, len, qx, qy, qz, dist);
      scan(dist, P + ob, len, row, k, sel);
    }
    bound = 0;
    for (std::size_t q = 0; q < m; ++q) bound = std::max(bound, best[q * rs + k - 1].d2);
  }

  for (std::size_t q = 0; q < m; ++q) {
    const std::size_t out = static_cast<std::size_t>(P[b + q]) * k;
    const KnnEntry* row = best + q * rs;
    for (std::size_t j = 0; j < k; ++j) out_idx[out + j] = row[j].id, out_d2[out + j] = row[j].d2;
  }
}

}  // namespace

namespace {

void check_tree_for_k(const FairSplitTree& tree, const NearPairs& pairs, std::size_t k) {
  if (tree.leaves.size() > 1 && tree.min_leaf < k + 1)
    throw Error(ErrorCode::invalid_argument, "knn_from_tree: tree built with min_leaf " + std::to_string(tree.min_leaf) +
                                                 ", expected >= k + 1 = " + std::to_string(k + 1));
  if (pairs.offsets.size() != tree.leaves.size() + 1)
    throw Error(ErrorCode::invalid_argument, "knn_from_tree: near pairs do not belong to this tree");
}

// The query phase into result arrays of n rows of k (every row is written in full).
void queries_into(const FairSplitTree& tree, const NearPairs& pairs, std::size_t k, KnnResult& result) {
  if (tree.size() < 2) return;
  tbb::enumerable_thread_specific<Scratch> scratch;
  index_t* out_idx = result.indices.data();
  double* out_d2 = result.dist2.data();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, tree.leaves.size(), 8),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      Scratch& s = scratch.local();
                      for (std::size_t a = r.begin(); a < r.end(); ++a) process_leaf(tree, pairs, a, k, s, out_idx, out_d2);
                    });
}

}  // namespace

KnnResult knn_from_tree(const FairSplitTree& tree, const NearPairs& pairs, std::size_t k) {
  if (k == 0) return KnnResult{};
  check_tree_for_k(tree, pairs, k);
  KnnResult result = make_knn_result(tree.size(), k);
  queries_into(tree, pairs, k, result);
  return result;
}

}  // namespace detail

KnnResult knn_wspd(const PointView& points, const KnnWspdOptions& options) {
  if (!(options.separation >= 2.0) || !std::isfinite(options.separation))
    throw Error(ErrorCode::invalid_argument,
                "knn_wspd: separation " + std::to_string(options.separation) + " is not a finite value >= 2");
  if (options.k == 0) {
    detail::check_knn_input(points, "knn_wspd");
    return KnnResult{};
  }
  const std::size_t n = points.size();
  if (n >= static_cast<std::size_t>(invalid_index))
    throw Error(ErrorCode::invalid_argument,
                "knn_wspd: " + std::to_string(n) + " points exceed the 32-bit index range");
  if (const int e = detail::working_scale_exponent(points); e != 0) {
    // Squared distances would overflow or underflow: neighbours from an exactly scaled copy, the
    // distances scaled back (inf where the true value exceeds a double).
    const std::vector<double> xyz = detail::scaled_copy(points, e);
    KnnResult r = knn_wspd(PointView(xyz.data(), n), options);
    for (double& d : r.dist2) d = std::ldexp(d, 2 * e);
    return r;
  }
  detail::FairSplitTreeOptions tree_options;
  tree_options.min_leaf = std::max(options.k + 1, options.leaf_size);
  tree_options.parallel_cutoff = options.parallel_cutoff;
  // The padding fill of the n*k output (a serial pass that also takes the arrays' first-touch page
  // faults, ~15% of the single-thread time at n = 1e6, k = 16) runs as two tasks beside the tree
  // build and the pair search instead of before the parallel query phase, so it no longer limits
  // the parallel speed-up. Each row is later overwritten in full, so the order is irrelevant.
  KnnResult result;
  result.k = options.k;
  result.indices.reserve(n * options.k);
  result.dist2.reserve(n * options.k);
  detail::advise_huge_pages(result.indices.data(), n * options.k * sizeof(index_t));
  detail::advise_huge_pages(result.dist2.data(), n * options.k * sizeof(double));
  detail::FairSplitTree tree;
  detail::NearPairs pairs;
  tbb::parallel_invoke(
      [&] {
        try {
          tree = detail::build_fair_split_tree(points, tree_options);
        } catch (const Error& e) {
          throw Error(e.code(), std::string("knn_wspd: ") + e.what());
        }
        pairs = detail::near_leaf_pairs(tree, options.separation, options.parallel_cutoff);
      },
      [&] { result.dist2.assign(n * options.k, detail::knn_inf); },
      [&] { result.indices.assign(n * options.k, invalid_index); });
  detail::check_tree_for_k(tree, pairs, options.k);
  detail::queries_into(tree, pairs, options.k, result);
  return result;
}

}  // namespace lfsrecon
