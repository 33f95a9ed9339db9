// knn_wspd: exact all-kNN from the near leaf pairs of a WSPD (contract in lfsrecon/knn/knn.hpp,
// design in lfsrecon/knn/knn_wspd.hpp). Query phase: one task per leaf; all queries of a leaf share
// its candidate leaves (own leaf, then near partners by increasing box distance). Per query the
// distances to a candidate leaf are computed into a small buffer by a branch-free (vectorisable)
// loop. The own leaf's candidates are ordered by rank (a branch-free all-pairs count of smaller
// distances, in float, exact whenever the floats are distinct; else sorted insertion), which
// builds the first row without one mispredicted insertion per candidate (profile at n = 1e6,
// k = 16: the own-leaf insertions were ~40% of the query kernel). Of a partner leaf, the
// candidates within the current k-th distance are selected without a branch (a bit mask from the
// same vector pass that computes their distances), and only those reach the sorted insertion
// (rows behind a -inf sentinel, so the shift loop has no bound check). A partner leaf is skipped
// for a query when the point-to-box lower bound exceeds that query's k-th distance (the queries
// within reach found as a bit mask of vector bounds against the rows' k-th distances, kept side by
// side), and for the whole leaf when the box-to-box bound exceeds the largest k-th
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
#include <cstddef>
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
  std::vector<KnnEntry> placed;     // own leaf: candidates placed at their ranks
  std::vector<double> dist;         // distances from one query to one candidate leaf
  std::vector<double> worst;        // k-th distance of each of the leaf's rows (SoA for vector compares)
  std::vector<float> fdist;         // `dist` rounded to float, for the own-leaf ranks
  std::vector<std::int32_t> rank;   // own-leaf candidate ranks of one query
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

// The kernel is one template over the vector width DW (doubles per vector; floats per vector are
// 2 DW), instantiated for the baseline ISA (DW = 2: SSE2 on x86-64) and, on x86-64, inside an
// avx2-target function (DW = 4) picked at run time. It uses only GCC vector extensions and SSE2
// intrinsics, which the avx2 instantiation lowers to 256-bit operations after inlining. Same bits
// in both: every operation is IEEE-exact, the operation order is the contract's in every lane, and
// -ffp-contract=off forbids FMA. (The previous target_clones build could not widen the rank vectors
// in its avx2 clone only; eight-lane vectors in the baseline clone ran it 2x slower.)
// (Explicit specialisations: GCC drops a vector_size that depends on a template parameter.)
template <int DW>
struct VecTypes;
template <>
struct VecTypes<2> {
  using f64 = double __attribute__((vector_size(16)));
  using f32 = float __attribute__((vector_size(16)));
  using i32 = std::int32_t __attribute__((vector_size(16)));
  [[gnu::always_inline]] static void splat(f64& v, double x) noexcept { v = f64{} + x; }
  [[gnu::always_inline]] static void splat(f32& v, float x) noexcept { v = f32{} + x; }
};
template <>
struct VecTypes<4> {
  using f64 = double __attribute__((vector_size(32)));
  using f32 = float __attribute__((vector_size(32)));
  using i32 = std::int32_t __attribute__((vector_size(32)));
  [[gnu::always_inline]] static void splat(f64& v, double x) noexcept { v = f64{} + x; }
  [[gnu::always_inline]] static void splat(f32& v, float x) noexcept { v = f32{} + x; }
};

template <int DW>
struct Vec {
  using f64 = typename VecTypes<DW>::f64;
  using f32 = typename VecTypes<DW>::f32;
  using i32 = typename VecTypes<DW>::i32;
  static constexpr std::size_t flanes = 2 * DW;
  // The own-leaf rank block: counters and candidates stay in registers (baseline: 6 + 6 of the 16
  // SSE registers with the broadcast; avx2: 5 + 5, so that leaves up to 40 points take one block).
  static constexpr std::size_t rank_vectors = DW == 4 ? 5 : 6;

  // Vectors pass by reference: a 256-bit vector by value would change the baseline ABI (-Wpsabi).
  [[gnu::always_inline]] static void load(f64& v, const double* p) noexcept { std::memcpy(&v, p, sizeof v); }
  // Broadcast as 0 + x: GCC splits an initialiser list of 256-bit lanes in this (baseline-target)
  // template into lane inserts even where it is inlined into the avx2 function, but a scalar added
  // to a vector becomes one add and one broadcast. Exact for every use here: 0 + x == x except that
  // -0 becomes +0, which compares equal, and a coordinate difference of zeros squares to +0 with
  // either sign.
  [[gnu::always_inline]] static void splat(f64& v, double x) noexcept { VecTypes<DW>::splat(v, x); }
  [[gnu::always_inline]] static void splat(f32& v, float x) noexcept { VecTypes<DW>::splat(v, x); }
  // Bit i set where lane i of a <= b.
  [[gnu::always_inline]] [[nodiscard]] static std::uint64_t le_bits(const f64& a, const f64& b) noexcept {
#if defined(__SSE2__)
    const f64 c = (f64)(a <= b);
    if constexpr (DW == 2) {
      return static_cast<std::uint64_t>(_mm_movemask_pd((__m128d)c));
    } else {
      // Only instantiated inside process_leaf_avx2. The AVX intrinsic cannot be named in this
      // baseline-target template, and two 128-bit movemasks of the halves cost five more
      // instructions per four candidates (~6% of the cube's kernel), so one vmovmskpd by asm.
      // Clang checks the asm operand against the template's own (baseline) target and rejects a
      // 256-bit "x" operand there, so it gets the lane loop (same bits).
#if defined(__clang__)
      std::uint64_t bits = 0;
      for (int i = 0; i < DW; ++i) bits |= static_cast<std::uint64_t>(c[i] != 0) << i;
      return bits;
#else
      int r;
      asm("vmovmskpd %1, %0" : "=r"(r) : "x"(c));
      return static_cast<std::uint64_t>(static_cast<unsigned>(r));
#endif
    }
#else
    std::uint64_t bits = 0;
    for (int i = 0; i < DW; ++i) bits |= static_cast<std::uint64_t>(a[i] <= b[i]) << i;
    return bits;
#endif
  }
};

// rank[j] += #{i < m : f[i] < f[j]} for the NV vectors of candidates from j0; each f[i] is broadcast
// against them (branch-free compares replacing m - 1 sorted insertions whose exits mispredict).
template <int DW, std::size_t NV>
[[gnu::always_inline]] inline std::int64_t rank_block(const float* __restrict f, std::size_t m, std::size_t j0,
                                                      std::int32_t* __restrict rank) noexcept {
  using V = Vec<DW>;
  typename V::f32 v[NV];
  typename V::i32 acc[NV];
  for (std::size_t t = 0; t < NV; ++t) {
    std::memcpy(&v[t], f + j0 + V::flanes * t, sizeof v[t]);
    acc[t] = typename V::i32{};
  }
  for (std::size_t i = 0; i < m; ++i) {
    typename V::f32 bi;
    V::splat(bi, f[i]);
    for (std::size_t t = 0; t < NV; ++t) acc[t] += bi < v[t];  // lanes of -1 where smaller
  }
  typename V::i32 total{};
  for (std::size_t t = 0; t < NV; ++t) {
    const typename V::i32 r = -acc[t];
    std::memcpy(rank + j0 + V::flanes * t, &r, sizeof r);
    total += r;
  }
  std::int64_t sum = 0;
  for (std::size_t l = 0; l < V::flanes; ++l) sum += total[l];
  return sum;  // of the block's ranks (each < m, at most 40 lanes: no int32 overflow for m < 5e7)
}

template <int DW, std::size_t NV>
[[gnu::always_inline]] inline std::int64_t rank_tail(const float* f, std::size_t m, std::size_t j0, std::size_t nv,
                                                     std::int32_t* rank) noexcept {
  if constexpr (NV > 1) {
    if (nv < NV) return rank_tail<DW, NV - 1>(f, m, j0, nv, rank);
  }
  return rank_block<DW, NV>(f, m, j0, rank);
}

// rank[j] = #{i < m : f[i] < f[j]} for j < m rounded up to a vector (f holds +inf from m on);
// returns the sum of these ranks, padding lanes included (added up in registers: a scalar pass
// over the ranks cost two instructions per candidate). Full blocks of rank_vectors, then one
// block of only the vectors the remaining candidates need (a leaf of 26 points took two full
// 24-lane blocks before).
template <int DW>
[[gnu::always_inline]] inline std::int64_t own_ranks(const float* __restrict f, std::size_t m,
                                                     std::int32_t* __restrict rank) noexcept {
  using V = Vec<DW>;
  constexpr std::size_t block = V::flanes * V::rank_vectors;
  std::int64_t sum = 0;
  std::size_t j0 = 0;
  for (; j0 + block <= m; j0 += block) sum += rank_block<DW, V::rank_vectors>(f, m, j0, rank);
  if (j0 < m) sum += rank_tail<DW, V::rank_vectors>(f, m, j0, (m - j0 + V::flanes - 1) / V::flanes, rank);
  return sum;
}

// Bits 0 .. n-1 (n <= 64).
[[nodiscard]] inline std::uint64_t low_bits(std::size_t n) noexcept { return n >= 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << n) - 1; }

// Bit q - q0 set for the queries q in [q0, qe) (q0 a multiple of 64, qe - q0 <= 64) whose
// point_box_dist2 to b is within their current k-th distance worst[q]; DW queries per vector
// operation. Same operations in the same order as point_box_dist2 (a vector select (a < b) ? b : a
// is std::max's definition), so the same bits. A query outside is skipped for this partner: its
// bound never exceeds a computed distance. The last vector may run past qe where `avail`
// coordinates (and worst, sized for it) can be read; those lanes are masked off, which is cheaper
// than a scalar tail.
template <int DW>
[[gnu::always_inline]] inline std::uint64_t queries_in_reach(const double* __restrict xs, const double* __restrict ys,
                                                             const double* __restrict zs, const double* __restrict worst,
                                                             std::size_t q0, std::size_t qe, std::size_t avail,
                                                             const FstNode& b) noexcept {
  using V = Vec<DW>;
  using f64 = typename V::f64;
  const double* axes[3] = {xs, ys, zs};
  std::uint64_t bits = 0;
  std::size_t q = q0;
  const std::size_t vend = std::min(qe + DW - 1, avail);
  for (; q + DW <= vend; q += DW) {
    f64 sum{};
    for (int d = 0; d < 3; ++d) {
      f64 p;
      V::load(p, axes[d] + q);
      const f64 below = b.lo[d] - p, above = p - b.hi[d], zero{};
      f64 g = below < above ? above : below;
      g = g < zero ? zero : g;
      sum = d == 0 ? g * g : sum + g * g;  // (gx*gx + gy*gy) + gz*gz
    }
    f64 w;
    V::load(w, worst + q);
    bits |= V::le_bits(sum, w) << (q - q0);
  }
  for (; q < qe; ++q) bits |= static_cast<std::uint64_t>(point_box_dist2(xs[q], ys[q], zs[q], b) <= worst[q]) << (q - q0);
  return bits & low_bits(qe - q0);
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

// One query against one partner leaf. The distances of DW candidates are computed and compared
// with the row's k-th distance in the same vector pass (a bit mask per 64 candidates), so the
// unpredictable accept/reject decision costs no branch and the distances are not read back to be
// compared; only the survivors (few once the row has tightened) reach the insertion, which
// re-checks against the shrinking k-th. Returns the row's k-th distance afterwards. As in
// queries_in_reach, the last vector may run past len where `avail` coordinates can be read (dist
// has room for it); its extra lanes are masked off.
template <int DW>
[[gnu::always_inline]] inline double scan_partner(const double* __restrict xs, const double* __restrict ys,
                                                  const double* __restrict zs, const index_t* ids, std::size_t len,
                                                  std::size_t avail, double qx, double qy, double qz, KnnEntry* row,
                                                  std::size_t k, double* __restrict dist) noexcept {
  using V = Vec<DW>;
  using f64 = typename V::f64;
  f64 vx, vy, vz;
  V::splat(vx, qx), V::splat(vy, qy), V::splat(vz, qz);
  double worst = row[k - 1].d2;
  for (std::size_t j0 = 0; j0 < len; j0 += 64) {
    const std::size_t end = std::min(len, j0 + 64);
    f64 w;
    V::splat(w, worst);
    std::uint64_t bits = 0;
    std::size_t j = j0;
    const std::size_t vend = std::min(end + DW - 1, avail);
    for (; j + DW <= vend; j += DW) {
      f64 cx, cy, cz;
      V::load(cx, xs + j), V::load(cy, ys + j), V::load(cz, zs + j);
      const f64 dx = vx - cx, dy = vy - cy, dz = vz - cz;
      const f64 d = dx * dx + dy * dy + dz * dz;
      std::memcpy(dist + j, &d, sizeof d);
      bits |= V::le_bits(d, w) << (j - j0);
    }
    for (; j < end; ++j) {
      dist[j] = contract_dist2(qx, qy, qz, xs[j], ys[j], zs[j]);
      bits |= static_cast<std::uint64_t>(dist[j] <= worst) << (j - j0);
    }
    bits &= low_bits(end - j0);
    while (bits != 0) {
      const std::size_t t = j0 + static_cast<std::size_t>(__builtin_ctzll(bits));
      bits &= bits - 1;
      worst = offer(dist[t], ids[t], row, k, worst);
    }
  }
  return worst;
}

// Largest of v[0..m), m >= 1 (all finite or +inf: max is exact, so any order gives the same value).
template <int DW>
[[gnu::always_inline]] inline double max_of(const double* v, std::size_t m) noexcept {
  using V = Vec<DW>;
  typename V::f64 acc, x;
  V::splat(acc, v[0]);
  std::size_t q = 0;
  for (; q + DW <= m; q += DW) {
    V::load(x, v + q);
    acc = acc < x ? x : acc;
  }
  double r = acc[0];
  for (int i = 1; i < DW; ++i) r = std::max(r, acc[i]);
  for (; q < m; ++q) r = std::max(r, v[q]);
  return r;
}

// Requests the cache lines of [p, p + bytes) for writing: the output rows of a leaf's queries are
// scattered over the n*k arrays (input order), so their misses are started before the leaf's work.
inline void prefetch_for_write(const void* p, std::size_t bytes) noexcept {
  const auto* c = static_cast<const char*>(p);
  const auto first = reinterpret_cast<std::uintptr_t>(c) & ~std::uintptr_t{63};
  const auto last = reinterpret_cast<std::uintptr_t>(c + bytes - 1);
  for (std::uintptr_t a = first; a <= last; a += 64) __builtin_prefetch(reinterpret_cast<const void*>(a), 1, 3);
}

// placed[rank[j]] = (dist[j], ids[j]) for j < m. Out of line: inlined into the kernel, its
// pointers lived in stack slots and were reloaded on every candidate (scalar code, so the
// baseline target costs the avx2 kernel nothing here).
[[gnu::noinline]] void place_by_rank(const std::int32_t* __restrict rank, const double* __restrict dist,
                                     const index_t* __restrict ids, std::size_t m, KnnEntry* __restrict placed) noexcept {
  for (std::size_t j = 0; j < m; ++j) placed[rank[j]] = KnnEntry{dist[j], ids[j]};
}

// Copies a row's k entries to the output's index and distance rows; with SSE2 two entries per step
// (their distances paired by one unpack, their indices by an unpack and a shuffle).
inline void write_row(const KnnEntry* row, std::size_t k, index_t* idx, double* d2) noexcept {
  std::size_t j = 0;
#if defined(__SSE2__)
  static_assert(sizeof(KnnEntry) == 16 && offsetof(KnnEntry, id) == 8);
  for (; j + 2 <= k; j += 2) {
    const __m128d e0 = _mm_loadu_pd(&row[j].d2), e1 = _mm_loadu_pd(&row[j + 1].d2);
    _mm_storeu_pd(d2 + j, _mm_unpacklo_pd(e0, e1));
    const __m128i ids = _mm_castpd_si128(_mm_unpackhi_pd(e0, e1));  // id0, padding, id1, padding
    _mm_storel_epi64(reinterpret_cast<__m128i*>(idx + j), _mm_shuffle_epi32(ids, _MM_SHUFFLE(3, 1, 2, 0)));
  }
#endif
  for (; j < k; ++j) idx[j] = row[j].id, d2[j] = row[j].d2;
}

template <int DW>
[[gnu::always_inline]] inline void process_leaf_t(const FairSplitTree& t, const NearPairs& np, std::size_t a,
                                                  std::size_t k, Scratch& s, index_t* out_idx, double* out_d2) {
  const FstNode& leaf = t.nodes[t.leaves[a]];
  const std::size_t b = leaf.begin, m = leaf.size();
  const double* X = t.x.data();
  const double* Y = t.y.data();
  const double* Z = t.z.data();
  const index_t* P = t.perm.data();
  const std::size_t n = t.size();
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
    const std::size_t padded = (t.max_leaf_size + 7) / 8 * 8;  // whole vectors of up to eight floats
    // dist and worst: room for a last vector past a leaf (masked lanes; see scan_partner).
    s.dist.resize(t.max_leaf_size + 8), s.placed.resize(t.max_leaf_size), s.worst.resize(t.max_leaf_size + 8);
    s.fdist.resize(padded), s.rank.resize(padded);
  }
  double* dist = s.dist.data();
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
    const std::size_t padded = (m + Vec<DW>::flanes - 1) / Vec<DW>::flanes * Vec<DW>::flanes;
    float* fdist = s.fdist.data();
    for (std::size_t j = m; j < padded; ++j) fdist[j] = std::numeric_limits<float>::infinity();
    std::int32_t* rank = s.rank.data();
    KnnEntry* placed = s.placed.data();
    const auto distinct_sum = static_cast<std::int64_t>((m - 1) * (m - 2) / 2);
    for (std::size_t q = 0; q < m; ++q) {
      distances(X + b, Y + b, Z + b, m, X[b + q], Y[b + q], Z[b + q], dist);
      for (std::size_t j = 0; j < m; ++j) fdist[j] = static_cast<float>(dist[j]);
      fdist[q] = std::numeric_limits<float>::infinity();
      // The padding lanes hold +inf like q's own, so each has q's rank: subtracted to leave the
      // candidates' sum.
      const std::int64_t sum = own_ranks<DW>(fdist, m, rank) - static_cast<std::int64_t>(padded - m) * rank[q];
      KnnEntry* row = best + q * rs;
      if (sum - rank[q] == distinct_sum && static_cast<std::size_t>(rank[q]) == m - 1) {
        // The ranks (q's own is m - 1: every candidate is finite) are a permutation: every
        // candidate is stored at its rank (no branch on a rank: GCC made the direct placement's
        // "rank < k" a mispredicted jump), then the first k slots are the row.
        place_by_rank(rank, dist, P + b, m, placed);
        std::memcpy(static_cast<void*>(row), placed, std::min(k, m - 1) * sizeof(KnnEntry));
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

  // Partners: the rows' k-th distances kept side by side, so that the queries within reach of a
  // partner (point-to-box bound <= k-th) are found by vector compares as a bit mask, and the
  // leaf's bound (largest k-th) by a vector max.
  double* worst = s.worst.data();
  for (std::size_t q = 0; q < m; ++q) worst[q] = best[q * rs + k - 1].d2;
  double bound = max_of<DW>(worst, m);
  for (index_t e = np.offsets[a]; e < np.offsets[a + 1]; ++e) {
    const FstNode& other = t.nodes[t.leaves[np.partners[e]]];
    if (floor_to_float(box_distance2(leaf, other)) > bound) break;  // rows are sorted by this bound
    const std::size_t ob = other.begin;
    // Coincident partner points sorted by index: only the first k can enter any row.
    const std::size_t len = zero_extent(other) ? std::min<std::size_t>(other.size(), k) : other.size();
    for (std::size_t q0 = 0; q0 < m; q0 += 64) {
      std::uint64_t bits = queries_in_reach<DW>(X + b, Y + b, Z + b, worst, q0, std::min(m, q0 + 64), n - b, other);
      while (bits != 0) {
        const std::size_t q = q0 + static_cast<std::size_t>(__builtin_ctzll(bits));
        bits &= bits - 1;
        worst[q] = scan_partner<DW>(X + ob, Y + ob, Z + ob, P + ob, len, n - ob, X[b + q], Y[b + q], Z[b + q],
                                    best + q * rs, k, dist);
      }
    }
    bound = max_of<DW>(worst, m);
  }

  for (std::size_t q = 0; q < m; ++q) {
    const std::size_t out = static_cast<std::size_t>(P[b + q]) * k;
    write_row(best + q * rs, k, out_idx + out, out_d2 + out);
  }
}

void process_leaf_baseline(const FairSplitTree& t, const NearPairs& np, std::size_t a, std::size_t k, Scratch& s,
                           index_t* out_idx, double* out_d2) {
  process_leaf_t<2>(t, np, a, k, s, out_idx, out_d2);
}

// The avx2 instantiation: 4-wide distances and bounds, 8-wide ranks (with the fused scan, the
// bit-mask query selection and the rank blocks sized to the leaf: 1044M -> 816M instructions in
// the query phase, 2e5 uniform cube, k = 16, one thread; the baseline instantiation 1360M -> 1238M
// against the previous default clone). Chosen at run time by __builtin_cpu_supports, not by an ifunc
// (target_clones), so it also runs under the sanitizers (an ifunc resolver runs before their runtime
// is set up).
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define LFSRECON_KNN_AVX2 1
__attribute__((target("avx2"))) void process_leaf_avx2(const FairSplitTree& t, const NearPairs& np, std::size_t a,
                                                       std::size_t k, Scratch& s, index_t* out_idx, double* out_d2) {
  process_leaf_t<4>(t, np, a, k, s, out_idx, out_d2);
}

bool cpu_has_avx2() noexcept {
  static const bool has = [] {
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") != 0;
  }();
  return has;
}
#endif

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
void queries_into(const FairSplitTree& tree, const NearPairs& pairs, std::size_t k, KnnResult& result,
                  KnnKernel kernel = KnnKernel::automatic) {
  if (tree.size() < 2) return;
  auto* leaf_fn = &process_leaf_baseline;
#if defined(LFSRECON_KNN_AVX2)
  if (kernel == KnnKernel::automatic && cpu_has_avx2()) leaf_fn = &process_leaf_avx2;
#else
  (void)kernel;
#endif
  tbb::enumerable_thread_specific<Scratch> scratch;
  index_t* out_idx = result.indices.data();
  double* out_d2 = result.dist2.data();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, tree.leaves.size(), 8),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      Scratch& s = scratch.local();
                      for (std::size_t a = r.begin(); a < r.end(); ++a) leaf_fn(tree, pairs, a, k, s, out_idx, out_d2);
                    });
}

}  // namespace

KnnResult knn_from_tree(const FairSplitTree& tree, const NearPairs& pairs, std::size_t k, KnnKernel kernel) {
  if (k == 0) return KnnResult{};
  check_tree_for_k(tree, pairs, k);
  KnnResult result = make_knn_result(tree.size(), k);
  queries_into(tree, pairs, k, result, kernel);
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
