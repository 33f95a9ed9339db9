// knn_wspd: exact all-kNN from the near leaf pairs of a WSPD (contract in lfsrecon/knn/knn.hpp,
// design in lfsrecon/knn/knn_wspd.hpp). Query phase: one task per leaf; all queries of a leaf share
// its candidate leaves (own leaf, then near partners by increasing box distance). Per query the
// distances to a candidate leaf are computed into a small buffer by a branch-free (vectorisable)
// loop. The own leaf's candidates are ordered by rank (a branch-free all-pairs count of smaller
// distances, in float, exact whenever the floats are distinct; else sorted insertion), which
// builds the first row without one mispredicted insertion per candidate (profile at n = 1e6,
// k = 16: the own-leaf insertions were ~40% of the query kernel). Of a partner leaf, the
// candidates within the current k-th distance are selected without a branch, and only those
// reach the sorted insertion (rows behind a -inf sentinel, so the shift loop has no bound
// check). A partner leaf is skipped for a query when the point-to-box lower bound exceeds that
// query's k-th distance, and for the whole leaf when the box-to-box bound exceeds the largest k-th
// distance of the leaf's queries (rows are sorted by box distance, so the loop stops there). Lower
// bounds use the same operation order as the distance, so with monotone rounding they never exceed
// a computed distance: ties are never pruned. The output rows of a leaf's queries (scattered in
// input order) are prefetched for writing when the leaf starts.
// knn_wspd fills the n*k output with padding in two tasks beside the tree build and the pair
// search, so that this serial, page-faulting pass overlaps parallel work instead of preceding the
// query phase (profile at n = 1e6, k = 16: ~15% of the single-thread time); the filled distance
// array is then lent to the pair search as its pair buffer.
// No allocation per point: thread-local scratch (enumerable_thread_specific) sized per leaf.
// Every row is computed from the same candidates in the same order whatever the schedule, so the
// bytes do not depend on the thread count.
#include "lfsrecon/knn/knn_wspd.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "../core/in_range.hpp"
#include "../core/working_scale.hpp"
#include "knn_internal.hpp"
#include "lfsrecon/core/error.hpp"

namespace lfsrecon {
namespace detail {
namespace {

struct Scratch {
  std::vector<KnnEntry> best;       // m rows of k: the current leaf's queries
  std::vector<double> dist;         // distances from one query to one candidate leaf
  std::vector<std::uint32_t> sel;   // own leaf: rank -> candidate; partners without SSE2: survivors
  std::vector<float> fdist;         // `dist` rounded to float, for the own-leaf ranks
  std::vector<std::int32_t> rank;   // own-leaf candidate ranks of one query
  std::vector<double> lower;        // point-to-box lower bounds of the leaf's queries to one partner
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

using f32x4 = float __attribute__((vector_size(16)));
using i32x4 = std::int32_t __attribute__((vector_size(16)));

// Candidates ranked per block of kRankLanes, whose counters stay in registers (six vectors of
// four: 13 of the 16 SSE registers with the broadcast). Four lanes also in the avx2 clone of
// process_leaf: eight-lane vectors ran the SSE2 clone 2x slower (GCC splits them poorly).
constexpr std::size_t kRankVectors = 6;
constexpr std::size_t kRankLanes = 4 * kRankVectors;

// rank[j] = #{i < m : f[i] < f[j]} for j < m; f holds +inf up to m rounded up to kRankLanes.
// Branch-free O(m^2) compares, four floats per operation (each f[i] broadcast against a block of
// candidates), replacing m - 1 sorted insertions whose shift-loop exits mispredict.
inline void own_ranks(const float* __restrict f, std::size_t m, std::int32_t* __restrict rank) noexcept {
  for (std::size_t j0 = 0; j0 < m; j0 += kRankLanes) {
    f32x4 v[kRankVectors];
    i32x4 acc[kRankVectors];
    for (std::size_t t = 0; t < kRankVectors; ++t) {
      std::memcpy(&v[t], f + j0 + 4 * t, sizeof v[t]);
      acc[t] = i32x4{0, 0, 0, 0};
    }
    for (std::size_t i = 0; i < m; ++i) {
      const float fi = f[i];
      const f32x4 bi = {fi, fi, fi, fi};
      for (std::size_t t = 0; t < kRankVectors; ++t) acc[t] += bi < v[t];  // lanes of -1 where smaller
    }
    for (std::size_t t = 0; t < kRankVectors; ++t) {
      const i32x4 r = -acc[t];
      std::memcpy(rank + j0 + 4 * t, &r, sizeof r);
    }
  }
}

// lower[q] = point_box_dist2 of the m queries to box b, two queries per vector operation before
// the per-query loop instead of one scalar bound per query. Same operations in the same order
// (a vector select (a < b) ? b : a is std::max's definition), so the same bits.
inline void point_box_bounds(const double* __restrict xs, const double* __restrict ys, const double* __restrict zs,
                             std::size_t m, const FstNode& b, double* __restrict lower) noexcept {
  using f64x2 = double __attribute__((vector_size(16)));
  const double* axes[3] = {xs, ys, zs};
  std::size_t q = 0;
  for (; q + 2 <= m; q += 2) {
    f64x2 sum = {0.0, 0.0};
    for (int d = 0; d < 3; ++d) {
      f64x2 p;
      std::memcpy(&p, axes[d] + q, sizeof p);
      const f64x2 below = b.lo[d] - p, above = p - b.hi[d], zero = {0.0, 0.0};
      f64x2 g = below < above ? above : below;
      g = g < zero ? zero : g;
      sum = d == 0 ? g * g : sum + g * g;  // (gx*gx + gy*gy) + gz*gz
    }
    std::memcpy(lower + q, &sum, sizeof sum);
  }
  if (q < m) lower[q] = point_box_dist2(xs[q], ys[q], zs[q], b);
}

inline void distances(const double* __restrict xs, const double* __restrict ys, const double* __restrict zs,
                      std::size_t len, double qx, double qy, double qz, double* __restrict out) noexcept {
  for (std::size_t j = 0; j < len; ++j) out[j] = contract_dist2(qx, qy, qz, xs[j], ys[j], zs[j]);
}

// Inserts candidate j if it beats the row's k-th entry; returns the (possibly smaller) k-th distance.
inline double offer(double d, index_t id, KnnEntry* row, std::size_t k, double worst) noexcept {
  if (d <= worst && (d < worst || id < row[k - 1].id)) {
    knn_insert_at(row, k - 1, d, id);
    return row[k - 1].d2;
  }
  return worst;
}

// Candidates that can enter the row (d <= current k-th) are first selected without a branch, so
// the unpredictable accept/reject decision costs no misprediction; only survivors (few once the
// row has tightened) reach the insertion, which re-checks against the shrinking k-th. With SSE2
// the selection is a bit mask (two compares per movemask, the survivors found by ctz); otherwise
// the positions are compacted into `sel`.
inline void scan(const double* dist, const index_t* ids, std::size_t len, KnnEntry* row, std::size_t k,
                 [[maybe_unused]] std::uint32_t* __restrict sel) noexcept {
  double worst = row[k - 1].d2;
#if defined(__SSE2__)
  for (std::size_t j0 = 0; j0 < len; j0 += 64) {
    const std::size_t end = std::min(len, j0 + 64);
    const __m128d w = _mm_set1_pd(worst);
    std::uint64_t bits = 0;
    std::size_t j = j0;
    for (; j + 2 <= end; j += 2) {
      const auto two = static_cast<std::uint64_t>(_mm_movemask_pd(_mm_cmple_pd(_mm_loadu_pd(dist + j), w)));
      bits |= two << (j - j0);
    }
    if (j < end) bits |= static_cast<std::uint64_t>(dist[j] <= worst) << (j - j0);
    while (bits != 0) {
      const std::size_t t = j0 + static_cast<std::size_t>(__builtin_ctzll(bits));
      bits &= bits - 1;
      worst = offer(dist[t], ids[t], row, k, worst);
    }
  }
#else
  std::size_t count = 0;
  for (std::size_t j = 0; j < len; ++j) {
    sel[count] = static_cast<std::uint32_t>(j);
    count += static_cast<std::size_t>(dist[j] <= worst);
  }
  for (std::size_t t = 0; t < count; ++t) worst = offer(dist[sel[t]], ids[sel[t]], row, k, worst);
#endif
}

// Requests the cache lines of [p, p + bytes) for writing: the output rows of a leaf's queries are
// scattered over the n*k arrays (input order), so their misses are started before the leaf's work.
inline void prefetch_for_write(const void* p, std::size_t bytes) noexcept {
  const auto* c = static_cast<const char*>(p);
  const auto first = reinterpret_cast<std::uintptr_t>(c) & ~std::uintptr_t{63};
  const auto last = reinterpret_cast<std::uintptr_t>(c + bytes - 1);
  for (std::uintptr_t a = first; a <= last; a += 64) __builtin_prefetch(reinterpret_cast<const void*>(a), 1, 3);
}

// The query kernel is compiled twice, for AVX2 and for the baseline ISA, and picked at load time
// (ifunc): 4-wide distance loops instead of 2-wide gave a 4-8% shorter query phase (1e6 torus,
// k = 16, one thread, four A/B runs). Same bits: every operation is IEEE-exact and FMA is neither
// enabled by the avx2 target nor allowed by -ffp-contract=off. ELF x86-64 only (needs ifunc).
// Not under the sanitizers: an ifunc resolver runs before their runtime is set up (a TSan build of
// a target_clones function crashes at load time; measured with GCC 12).
#if defined(__has_feature)
#if __has_feature(thread_sanitizer) || __has_feature(address_sanitizer) || __has_feature(memory_sanitizer)
#define LFSRECON_KNN_SANITIZED 1
#endif
#endif
#if defined(__SANITIZE_THREAD__) || defined(__SANITIZE_ADDRESS__)
#define LFSRECON_KNN_SANITIZED 1
#endif
#if defined(__x86_64__) && defined(__ELF__) && (defined(__GNUC__) || defined(__clang__)) && !defined(LFSRECON_KNN_SANITIZED)
#define LFSRECON_KNN_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define LFSRECON_KNN_CLONES
#endif

LFSRECON_KNN_CLONES void process_leaf(const FairSplitTree& t, const NearPairs& np, std::size_t a, std::size_t k,
                                      Scratch& s, index_t* out_idx, double* out_d2) {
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
  if (s.dist.size() < t.max_leaf_size) {
    const std::size_t padded = (t.max_leaf_size + kRankLanes - 1) / kRankLanes * kRankLanes;
    s.dist.resize(t.max_leaf_size), s.sel.resize(t.max_leaf_size), s.fdist.resize(padded), s.rank.resize(padded);
    s.lower.resize(t.max_leaf_size);
  }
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
    // Own leaf: the m - 1 candidates of a query are placed by rank, the count of strictly smaller
    // distances rounded to float (the query's own slot and the padding hold +inf and count for
    // nobody). Rounding to float is monotone, so distinct floats order the doubles exactly; then
    // the ranks are a permutation and sum to (m-1)(m-2)/2. Any equal floats (a tie of the doubles,
    // or two doubles rounding together) make the sum smaller, and that row is built by sorted
    // insertion of the doubles instead (ties ordered by index).
    const std::size_t padded = (m + kRankLanes - 1) / kRankLanes * kRankLanes;
    float* fdist = s.fdist.data();
    for (std::size_t j = m; j < padded; ++j) fdist[j] = std::numeric_limits<float>::infinity();
    std::int32_t* rank = s.rank.data();
    const auto distinct_sum = static_cast<std::int64_t>((m - 1) * (m - 2) / 2);
    std::uint32_t* inv = s.sel.data();  // rank -> candidate (sel is free until the partners)
    for (std::size_t q = 0; q < m; ++q) {
      distances(X + b, Y + b, Z + b, m, X[b + q], Y[b + q], Z[b + q], dist);
      for (std::size_t j = 0; j < m; ++j) fdist[j] = static_cast<float>(dist[j]);
      fdist[q] = std::numeric_limits<float>::infinity();
      own_ranks(fdist, m, rank);
      KnnEntry* row = best + q * rs;
      std::int64_t sum = 0;
      for (std::size_t j = 0; j < m; ++j) sum += rank[j];
      if (sum - rank[q] == distinct_sum && static_cast<std::size_t>(rank[q]) == m - 1) {
        // The ranks (q's own is m - 1: every candidate is finite) are a permutation: invert it,
        // then copy the best k in order. No branch on a rank (GCC made the direct placement's
        // "rank < k" a mispredicted jump).
        for (std::size_t j = 0; j < m; ++j) inv[rank[j]] = static_cast<std::uint32_t>(j);
        const std::size_t take = std::min(k, m - 1);
        for (std::size_t r = 0; r < take; ++r) row[r] = KnnEntry{dist[inv[r]], P[b + inv[r]]};
        continue;
      }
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
    if (floor_to_float(box_distance2(leaf, other)) > bound) break;  // rows are sorted by this bound
    const std::size_t ob = other.begin;
    // Coincident partner points sorted by index: only the first k can enter any row.
    const std::size_t len = zero_extent(other) ? std::min<std::size_t>(other.size(), k) : other.size();
    double* lower = s.lower.data();
    point_box_bounds(X + b, Y + b, Z + b, m, other, lower);
    for (std::size_t q = 0; q < m; ++q) {
      KnnEntry* row = best + q * rs;
      if (lower[q] > row[k - 1].d2) continue;
      distances(X + ob, Y + ob, Z + ob, len, X[b + q], Y[b + q], Z[b + q], dist);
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

namespace {

KnnResult knn_wspd_impl(const PointView& points, const KnnWspdOptions& options, bool check_scale) {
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
  if (const int e = check_scale ? detail::working_scale_exponent(points) : 0; e != 0) {
    // Squared distances would overflow or underflow: neighbours from an exactly scaled copy, the
    // distances scaled back (inf where the true value exceeds a double).
    const std::vector<double> xyz = detail::scaled_copy(points, e);
    KnnResult r = knn_wspd_impl(PointView(xyz.data(), n), options, false);
    for (double& d : r.dist2) d = std::ldexp(d, 2 * e);
    return r;
  }
  detail::FairSplitTreeOptions tree_options;
  // Default leaves of >= k + 1 + k/4 points rather than the k + 1 the exactness needs: with the
  // own leaf ranked in registers a few more points per leaf cost less than the partner visits they
  // save (1e6 torus, one thread, query phase + build: k = 8 -10%, k = 16 -5 to -8%, k = 32 even).
  tree_options.min_leaf = options.leaf_size == 0 ? options.k + 1 + options.k / 4
                                                 : std::max(options.k + 1, options.leaf_size);
  tree_options.parallel_cutoff = options.parallel_cutoff;
  // The padding fill of the n*k output (a serial pass that also takes the arrays' first-touch page
  // faults, ~15% of the single-thread time at n = 1e6, k = 16) runs as two tasks beside the tree
  // build (the indices' also beside the pair search) instead of before the parallel query phase,
  // so it no longer limits the parallel speed-up. Each row is later overwritten in full, so the
  // order is irrelevant, and the distances' memory can serve the pair search as scratch.
  KnnResult result;
  result.k = options.k;
  result.indices.reserve(n * options.k);
  result.dist2.reserve(n * options.k);
  detail::advise_huge_pages(result.indices.data(), n * options.k * sizeof(index_t));
  detail::advise_huge_pages(result.dist2.data(), n * options.k * sizeof(double));
  detail::FairSplitTree tree;
  detail::NearPairs pairs;
  // The distance output, filled beside the tree build, is then lent to the pair search as its pair
  // buffer (every row is overwritten by the queries).
  tbb::parallel_invoke(
      [&] {
        tbb::parallel_invoke(
            [&] {
              try {
                tree = detail::build_fair_split_tree(points, tree_options);
              } catch (const Error& e) {
                throw Error(e.code(), std::string("knn_wspd: ") + e.what());
              }
            },
            [&] { result.dist2.assign(n * options.k, detail::knn_inf); });
        pairs = detail::near_leaf_pairs(tree, options.separation, options.parallel_cutoff, 10.0,
                                        std::span<double>(result.dist2));
      },
      [&] { result.indices.assign(n * options.k, invalid_index); });
  detail::check_tree_for_k(tree, pairs, options.k);
  detail::queries_into(tree, pairs, options.k, result);
  return result;
}

}  // namespace

KnnResult knn_wspd(const PointView& points, const KnnWspdOptions& options) { return knn_wspd_impl(points, options, true); }

KnnResult detail::knn_wspd_in_range(const PointView& points, const KnnWspdOptions& options) {
  return knn_wspd_impl(points, options, false);
}

}  // namespace lfsrecon
