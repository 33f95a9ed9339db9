// Fair split tree build and near-pair generation (see lfsrecon/knn/fair_split_tree.hpp for the
// contract and the separation argument). Build: O(n) per tree level, parallel_invoke above the
// cutoff; node ids are assigned from per-subtree capacities (not by an atomic counter), so the
// node array is identical for any thread count. Near pairs: parallel FindPairs counting each
// leaf's pairs and buffering them up to a memory budget (else a second traversal fills the rows),
// then a CSR whose rows are sorted, so the result is schedule-independent.
#include "lfsrecon/knn/fair_split_tree.hpp"

#include <algorithm>
#include <atomic>
#include <bit>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/task_arena.h>

#include "../core/memory_layout.hpp"
#include "knn_internal.hpp"
#include "lfsrecon/core/error.hpp"

namespace lfsrecon::detail {
namespace {

using Box = Box3;

// Beyond this depth every split is a median split, which bounds the depth by
// kMidpointDepth + log2(n) even for adversarial (e.g. geometrically spaced) inputs.
constexpr int kMidpointDepth = 48;

struct Builder {
  double* x;
  double* y;
  double* z;
  index_t* perm;
  FstNode* nodes;
  std::size_t min_leaf;
  std::size_t cutoff;

  // Upper bound on the nodes of a subtree with m points: leaves hold >= min_leaf points, so a
  // subtree has at most m / min_leaf leaves (one leaf when m < min_leaf, only possible at the root).
  [[nodiscard]] std::size_t capacity(std::size_t m) const noexcept {
    return m < min_leaf ? 1 : 2 * (m / min_leaf) - 1;
  }

  [[nodiscard]] double* axis(int d) const noexcept { return d == 0 ? x : (d == 1 ? y : z); }

  void swap_points(std::size_t i, std::size_t j) const noexcept {
    std::swap(x[i], x[j]);
    std::swap(y[i], y[j]);
    std::swap(z[i], z[j]);
    std::swap(perm[i], perm[j]);
  }

  // Two points per step in vector registers: six independent min/max chains instead of one
  // dependent chain per coordinate. min and max are exact, so the box does not depend on the order
  // (up to the sign of a zero bound, which no distance, gap or midpoint computed from it sees).
  [[nodiscard]] Box box_of(std::size_t b, std::size_t e) const noexcept {
    using f64x2 = double __attribute__((vector_size(16)));
    constexpr double inf = std::numeric_limits<double>::infinity();
    f64x2 lo[3] = {{inf, inf}, {inf, inf}, {inf, inf}};
    f64x2 hi[3] = {{-inf, -inf}, {-inf, -inf}, {-inf, -inf}};
    const double* axes[3] = {x, y, z};
    std::size_t i = b;
    for (; i + 2 <= e; i += 2) {
      for (int d = 0; d < 3; ++d) {
        f64x2 v;
        std::memcpy(&v, axes[d] + i, sizeof v);
        lo[d] = v < lo[d] ? v : lo[d];
        hi[d] = v > hi[d] ? v : hi[d];
      }
    }
    Box box;
    for (int d = 0; d < 3; ++d) {
      box.lo[d] = std::min(lo[d][0], lo[d][1]);
      box.hi[d] = std::max(hi[d][0], hi[d][1]);
    }
    if (i < e) box.grow(x[i], y[i], z[i]);
    return box;
  }

  // Partitions [b, e) into c < mid, then c >= mid; returns the cut. Block partition (Edelkamp &
  // Weiss, BlockQuicksort 2016): the sides of a block are recorded as offsets without a branch and
  // misplaced pairs swapped afterwards, since the c < mid test is a coin flip for the branch
  // predictor (the plain scan spent most of the build in mispredictions). The last <= 2 blocks
  // are partitioned by the plain scan.
  [[nodiscard]] std::size_t partition_at(std::size_t b, std::size_t e, const double* c, double mid) const noexcept {
    constexpr std::size_t block = 64;
    std::uint8_t off_l[block], off_r[block];
    std::size_t l = b, r = e;  // [b, l) < mid <= [r, e)
    std::size_t nl = 0, nr = 0, sl = 0, sr = 0;  // pending offsets and their starts
    while (r - l > 2 * block) {
      if (nl == 0) {
        sl = 0;
        for (std::size_t t = 0; t < block; ++t) {
          off_l[nl] = static_cast<std::uint8_t>(t);
          nl += static_cast<std::size_t>(!(c[l + t] < mid));
        }
      }
      if (nr == 0) {
        sr = 0;
        for (std::size_t t = 0; t < block; ++t) {
          off_r[nr] = static_cast<std::uint8_t>(t);
          nr += static_cast<std::size_t>(c[r - 1 - t] < mid);
        }
      }
      const std::size_t pairs = std::min(nl, nr);
      for (std::size_t t = 0; t < pairs; ++t) swap_points(l + off_l[sl + t], r - 1 - off_r[sr + t]);
      nl -= pairs, nr -= pairs, sl += pairs, sr += pairs;
      if (nl == 0) l += block;
      if (nr == 0) r -= block;
    }
    // A block with pending offsets lies inside [l, r): the plain scan handles it like the rest.
    while (true) {
      while (l < r && c[l] < mid) ++l;
      while (l < r && !(c[r - 1] < mid)) --r;
      if (l >= r) break;
      swap_points(l, r - 1);
      ++l, --r;
    }
    return l;
  }

  // Quickselect (Hoare/Wirth) on axis d: afterwards c[i] <= c[t] <= c[j] for i < t < j.
  void select(std::size_t b, std::size_t e, std::size_t t, int d) const noexcept {
    const double* c = axis(d);
    const auto tt = static_cast<std::ptrdiff_t>(t);
    auto l = static_cast<std::ptrdiff_t>(b), r = static_cast<std::ptrdiff_t>(e) - 1;
    while (l < r) {
      const double pivot = c[tt];
      std::ptrdiff_t i = l, j = r;
      do {
        while (c[i] < pivot) ++i;
        while (pivot < c[j]) --j;
        if (i <= j) {
          swap_points(static_cast<std::size_t>(i), static_cast<std::size_t>(j));
          ++i;
          --j;
        }
      } while (i <= j);
      if (j < tt) l = i;
      if (tt < i) r = j;
    }
  }

  void make_leaf(FstNode& node, std::size_t b, std::size_t e, bool coincident) const {
    node.left = invalid_index;
    // Coincident points: order by input index, so a query needs only the first k of them.
    if (coincident) std::sort(perm + b, perm + e);
  }

  void build(std::size_t id, std::size_t b, std::size_t e, const Box& box, int depth) const {
    FstNode& node = nodes[id];
    for (int d = 0; d < 3; ++d) node.lo[d] = box.lo[d], node.hi[d] = box.hi[d];
    node.begin = static_cast<index_t>(b);
    node.end = static_cast<index_t>(e);
    const std::size_t m = e - b;
    int dim = 0;
    double extent = box.hi[0] - box.lo[0];
    for (int d = 1; d < 3; ++d) {
      if (box.hi[d] - box.lo[d] > extent) extent = box.hi[d] - box.lo[d], dim = d;
    }
    const bool coincident = !(extent > 0);
    if (m < 2 * min_leaf || coincident) {
      make_leaf(node, b, e, coincident);
      return;
    }
    const double* c = axis(dim);
    Box left_box, right_box;
    std::size_t cut = b;
    bool balanced = false;
    if (depth < kMidpointDepth) {
      const double mid = box.lo[dim] + 0.5 * extent;
      cut = partition_at(b, e, c, mid);
      balanced = cut - b >= min_leaf && e - cut >= min_leaf;
    }
    if (!balanced) {
      // The midpoint leaves a side too small for the bucket corollary: cut at the median instead
      // (both sides then hold >= min_leaf points because m >= 2 * min_leaf).
      cut = b + m / 2;
      select(b, e, cut, dim);
    }
    left_box = box_of(b, cut);
    right_box = box_of(cut, e);
    const std::size_t left_id = id + 1;
    const std::size_t right_id = left_id + capacity(cut - b);
    node.left = static_cast<index_t>(left_id);
    node.right = static_cast<index_t>(right_id);
    if (m >= cutoff) {
      tbb::parallel_invoke([&] { build(left_id, b, cut, left_box, depth + 1); },
                           [&] { build(right_id, cut, e, right_box, depth + 1); });
    } else {
      build(left_id, b, cut, left_box, depth + 1);
      build(right_id, cut, e, right_box, depth + 1);
    }
  }
};

[[nodiscard]] double diam2(const FstNode& a) noexcept {
  const double ex = a.hi[0] - a.lo[0];
  const double ey = a.hi[1] - a.lo[1];
  const double ez = a.hi[2] - a.lo[2];
  return ex * ex + ey * ey + ez * ez;
}

// FindPairs over the tree; `emit(sink, la, lb)` receives each near leaf pair once (la < lb), with
// the sink `get_sink()` returned on the thread that found it. The sink is fetched once per
// sequential subtree, not per pair: a thread-local lookup is a hash probe, ~2% of the uniform
// cube's kNN instructions when it was made per pair. (A sequential subtree runs on one thread from
// start to end, so its sink stays the right one.)
template <typename GetSink, typename Emit>
struct PairFinder {
  using Sink = std::remove_reference_t<decltype(std::declval<GetSink&>()())>;
  const FstNode* nodes;
  const double* diam;  // diam2 of every node, computed once: the test below needed up to four per call
  double c2;
  std::size_t cutoff;
  GetSink get_sink;
  Emit emit;

  [[nodiscard]] bool separated(const FstNode& a, const FstNode& b, double da, double db) const noexcept {
    return box_distance2(a, b) > c2 * std::max(da, db);
  }

  // The separation test sits before the recursive call, not at its start: most pairs tested are
  // separated, and a call (prologue, epilogue) cost more than the test.
  [[gnu::always_inline]] void find_if_near(index_t ia, index_t ib, Sink* sink) const {
    if (!separated(nodes[ia], nodes[ib], diam[ia], diam[ib])) find(ia, ib, sink);
  }

  // Precondition: (ia, ib) not separated. sink: the calling thread's, or null above the cutoff
  // (parallel part: fetched where needed).
  void find(index_t ia, index_t ib, Sink* sink) const {
    const FstNode& a = nodes[ia];
    const FstNode& b = nodes[ib];
    const double da = diam[ia], db = diam[ib];
    if (a.is_leaf() && b.is_leaf()) {
      emit(sink != nullptr ? *sink : get_sink(), std::min(a.right, b.right), std::max(a.right, b.right));
      return;
    }
    const bool split_a = b.is_leaf() || (!a.is_leaf() && da >= db);
    const index_t s = split_a ? ia : ib;
    const index_t other = split_a ? ib : ia;
    const index_t c0 = nodes[s].left, c1 = nodes[s].right;
    if (static_cast<std::size_t>(a.size()) + b.size() >= cutoff) {
      tbb::parallel_invoke([&] { find_if_near(c0, other, nullptr); }, [&] { find_if_near(c1, other, nullptr); });
    } else {
      if (sink == nullptr) sink = &get_sink();
      find_if_near(c0, other, sink);
      find_if_near(c1, other, sink);
    }
  }

  void visit(index_t u, Sink* sink) const {
    const FstNode& node = nodes[u];
    if (node.is_leaf()) return;
    if (node.size() >= cutoff) {
      tbb::parallel_invoke([&] { visit(node.left, nullptr); }, [&] { visit(node.right, nullptr); },
                           [&] { find_if_near(node.left, node.right, nullptr); });
    } else {
      if (sink == nullptr) sink = &get_sink();
      visit(node.left, sink);
      visit(node.right, sink);
      find_if_near(node.left, node.right, sink);
    }
  }
};

template <typename GetSink, typename Emit>
void find_pairs(const FairSplitTree& tree, double c2, std::size_t cutoff, GetSink get_sink, Emit emit) {
  std::vector<double> diam(tree.nodes.size());
  for (std::size_t i = 0; i < diam.size(); ++i) diam[i] = diam2(tree.nodes[i]);
  const PairFinder<GetSink, Emit> finder{tree.nodes.data(), diam.data(), c2, std::max<std::size_t>(cutoff, 1), get_sink, emit};
  finder.visit(0, nullptr);
}

// A thread's pair buffer: chunks of one size, so that it holds at most one chunk of slack and never
// copies itself while it grows (a doubling vector held up to twice its pairs at its peak). A chunk
// is either carved from the borrowed memory or owned; pairs are stored by memcpy because borrowed
// memory holds doubles.
struct PairChunks {
  std::vector<std::byte*> chunks;
  std::vector<std::unique_ptr<std::uint64_t[]>> owned;
  std::size_t fill = ~std::size_t{0};  // pairs in the last chunk (none yet: "full")
};

}  // namespace

FairSplitTree build_fair_split_tree(const PointView& points, const FairSplitTreeOptions& options) {
  if (options.min_leaf == 0) throw Error(ErrorCode::invalid_argument, "build_fair_split_tree: min_leaf must be >= 1");
  const std::size_t n = points.size();
  if (n >= static_cast<std::size_t>(invalid_index))
    throw Error(ErrorCode::invalid_argument,
                "build_fair_split_tree: " + std::to_string(n) + " points exceed the 32-bit index range");
  FairSplitTree t;
  t.min_leaf = options.min_leaf;
  if (n == 0) return t;
  t.x.resize(n);
  t.y.resize(n);
  t.z.resize(n);
  t.perm.resize(n);

  // Copy to SoA, check finiteness and compute the root box in one parallel pass. min/max are exact
  // and order-independent, so combining per-thread boxes is deterministic.
  std::atomic<std::size_t> first_bad{std::numeric_limits<std::size_t>::max()};
  tbb::enumerable_thread_specific<Box> boxes;
  const auto* base = static_cast<const unsigned char*>(points.data());
  const std::size_t stride = points.stride_bytes();
  with_scalar(points, [&](auto tag) {
    using T = std::remove_cv_t<std::remove_pointer_t<decltype(tag)>>;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& r) {
      Box& box = boxes.local();
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        const double px = view_coord<T>(base, stride, i, 0);
        const double py = view_coord<T>(base, stride, i, 1);
        const double pz = view_coord<T>(base, stride, i, 2);
        if (!(std::isfinite(px) && std::isfinite(py) && std::isfinite(pz))) {
          std::size_t cur = first_bad.load(std::memory_order_relaxed);
          while (i < cur && !first_bad.compare_exchange_weak(cur, i, std::memory_order_relaxed)) {
          }
          return;
        }
        t.x[i] = px, t.y[i] = py, t.z[i] = pz;
        t.perm[i] = static_cast<index_t>(i);
        box.grow(px, py, pz);
      }
    });
  });
  if (first_bad.load() != std::numeric_limits<std::size_t>::max())
    throw Error(ErrorCode::invalid_argument, "build_fair_split_tree: point " + std::to_string(first_bad.load()) +
                                                 " has a non-finite coordinate (expected finite x, y, z)");
  Box root;
  for (const Box& b : boxes) root.merge(b);

  Builder builder{t.x.data(), t.y.data(), t.z.data(), t.perm.data(), nullptr, options.min_leaf,
                  std::max<std::size_t>(options.parallel_cutoff, 2 * options.min_leaf)};
  t.nodes.resize(builder.capacity(n));
  builder.nodes = t.nodes.data();
  builder.build(0, 0, n, root, 0);

  // Node ids follow a preorder with gaps, so increasing ids visit the leaves in point order.
  for (std::size_t id = 0; id < t.nodes.size(); ++id) {
    FstNode& node = t.nodes[id];
    if (node.end > node.begin && node.is_leaf()) {
      node.right = static_cast<index_t>(t.leaves.size());
      t.leaves.push_back(static_cast<index_t>(id));
      t.max_leaf_size = std::max<std::size_t>(t.max_leaf_size, node.size());
    }
  }
  return t;
}

NearPairs near_leaf_pairs(const FairSplitTree& tree, double separation, std::size_t parallel_cutoff,
                          double buffer_bytes_per_point, std::span<double> borrowed) {
  if (!(separation >= 2.0) || !std::isfinite(separation))
    throw Error(ErrorCode::invalid_argument,
                "near_leaf_pairs: separation " + std::to_string(separation) + " is not a finite value >= 2");
  const std::size_t leaves = tree.leaves.size();
  NearPairs np;
  np.offsets.assign(leaves + 1, 0);
  if (leaves < 2) return np;
  const double half = separation / 2;
  const double c2 = half * half;

  // The pass counts every leaf's pairs (thread-local rows: a few hundred kB) and buffers the pairs
  // while they fit the budget. A CSR needs the row lengths before it can be filled, so buffered
  // pairs are held twice for a moment (8 bytes each in the buffers, 8 in the rows). On a surface
  // that is ~0.5 pairs per point; in a volume ~2.3 (a leaf has ~110 near partners), which would take
  // the peak past the 64 bytes per point the kNN allows beside its output. Past the budget the pass
  // only counts, the buffers are dropped, and a second traversal writes each pair straight into its
  // rows (measured, 1e6 uniform cube, 2 threads: 394 ms with unlimited buffers, 656 ms when the
  // pass was abandoned at the budget and two more traversals counted and filled).
  // The budget (clamped, so that inf is 1e6 bytes per point) less the thread-local count rows;
  // chunks of up to 8192 pairs (64 KiB), smaller where the budget must cover every thread's first
  // chunk (small inputs, many threads), so whether the pass stays buffered hardly depends on the
  // thread count (the result never does).
  const std::size_t threads = static_cast<std::size_t>(std::max(1, tbb::this_task_arena::max_concurrency()));
  const double budget_bytes = std::min(std::max(0.0, buffer_bytes_per_point), 1e6) * static_cast<double>(tree.perm.size()) -
                              static_cast<double>(threads * (leaves + 1) * sizeof(index_t));
  const auto budget_pairs = static_cast<std::size_t>(std::max(0.0, budget_bytes) / sizeof(std::uint64_t));
  const std::size_t chunk = std::clamp<std::size_t>(budget_pairs / (4 * threads), 256, std::size_t{1} << 13);
  // Borrowed memory first (chunks claimed by one atomic cursor), then owned chunks within the
  // budget: a volume's pairs (~18 bytes per point) fit the n*k distances knn_wspd lends, so its
  // pass stays one traversal without raising the peak (1e6 uniform cube, k = 16: the second
  // traversal was ~11% of the kNN's instructions).
  const std::size_t borrowed_chunks = borrowed.size() / chunk;
  std::atomic<std::size_t> next_borrowed{0};
  std::atomic<std::size_t> buffered{0};
  std::atomic<bool> over{false};
  {
    // The counts and the pair buffer share one thread-local (find_pairs fetches it per subtree).
    struct PassLocal {
      std::vector<index_t> counts;
      PairChunks pc;
    };
    tbb::enumerable_thread_specific<PassLocal> locals([&] { return PassLocal{std::vector<index_t>(leaves + 1, 0), {}}; });
    find_pairs(tree, c2, parallel_cutoff, [&]() -> PassLocal& { return locals.local(); }, [&](PassLocal& local, index_t la, index_t lb) {
      ++local.counts[la + 1];
      ++local.counts[lb + 1];
      if (over.load(std::memory_order_relaxed)) return;
      PairChunks& pc = local.pc;
      if (pc.fill >= chunk) {
        if (const std::size_t c = next_borrowed.fetch_add(1, std::memory_order_relaxed); c < borrowed_chunks) {
          pc.chunks.push_back(reinterpret_cast<std::byte*>(borrowed.data() + c * chunk));
        } else {
          if (buffered.fetch_add(chunk, std::memory_order_relaxed) + chunk > budget_pairs) {
            over.store(true, std::memory_order_relaxed);
            return;
          }
          pc.owned.push_back(std::make_unique_for_overwrite<std::uint64_t[]>(chunk));
          pc.chunks.push_back(reinterpret_cast<std::byte*>(pc.owned.back().get()));
        }
        pc.fill = 0;
      }
      const std::uint64_t pair = (static_cast<std::uint64_t>(la) << 32) | lb;
      std::memcpy(pc.chunks.back() + sizeof pair * pc.fill++, &pair, sizeof pair);
    });
    for (PassLocal& local : locals) {
      for (std::size_t a = 1; a <= leaves; ++a) np.offsets[a] += local.counts[a];
      std::vector<index_t>().swap(local.counts);
      if (over.load()) local.pc = PairChunks{};  // before the rows are allocated
    }
    for (std::size_t a = 0; a < leaves; ++a) np.offsets[a + 1] += np.offsets[a];
    np.partners.resize(np.offsets[leaves]);
    if (!over.load()) {
      std::vector<index_t> cursor(np.offsets.begin(), np.offsets.end() - 1);
      for (const PassLocal& local : locals) {
        const PairChunks& pc = local.pc;
        for (std::size_t c = 0; c < pc.chunks.size(); ++c) {
          const std::size_t m = c + 1 == pc.chunks.size() ? pc.fill : chunk;
          for (std::size_t i = 0; i < m; ++i) {
            std::uint64_t p;
            std::memcpy(&p, pc.chunks[c] + sizeof p * i, sizeof p);
            const auto la = static_cast<index_t>(p >> 32), lb = static_cast<index_t>(p & 0xffffffffu);
            np.partners[cursor[la]++] = lb;
            np.partners[cursor[lb]++] = la;
          }
        }
      }
    }
  }
  if (over.load()) {
    // Rows are filled in schedule order here; the sort below makes them deterministic.
    std::vector<index_t> cursor(np.offsets.begin(), np.offsets.end() - 1);
    int no_sink = 0;  // the fill needs no thread-local state
    find_pairs(tree, c2, parallel_cutoff, [&]() -> int& { return no_sink; }, [&](int&, index_t la, index_t lb) {
      np.partners[std::atomic_ref<index_t>(cursor[la]).fetch_add(1, std::memory_order_relaxed)] = lb;
      np.partners[std::atomic_ref<index_t>(cursor[lb]).fetch_add(1, std::memory_order_relaxed)] = la;
    });
  }
  // Rows sorted by (box distance rounded down to float, leaf id): deterministic, and lets the kNN
  // kernel stop at the first partner whose box is beyond every query's current k-th distance. One
  // 64-bit key per entry (uniform cube, 2e5 points: the sort with (double, id) pairs was ~8% of the
  // kNN's instructions).
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, leaves, 256), [&](const tbb::blocked_range<std::size_t>& r) {
    std::vector<std::uint64_t> row;
    for (std::size_t a = r.begin(); a < r.end(); ++a) {
      const FstNode& na = tree.nodes[tree.leaves[a]];
      row.clear();
      for (index_t e = np.offsets[a]; e < np.offsets[a + 1]; ++e) {
        const index_t b = np.partners[e];
        const float d = floor_to_float(box_distance2(na, tree.nodes[tree.leaves[b]]));
        row.push_back((std::uint64_t{std::bit_cast<std::uint32_t>(d)} << 32) | b);  // d >= 0: bits order as d
      }
      std::sort(row.begin(), row.end());
      for (std::size_t e = 0; e < row.size(); ++e) np.partners[np.offsets[a] + e] = static_cast<index_t>(row[e]);
    }
  });
  return np;
}

}  // namespace lfsrecon::detail
