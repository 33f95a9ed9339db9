// Step 2: neighbourhood graph from per-sample candidate sets (the kNN row, plus a Morton-grid ball
// search where the row does not reach c*phi), made symmetric locally wherever both endpoints see
// each other, with the few remaining one-sided pairs added from a sorted side list. Contract and
// complexity in neighbourhood_graph.hpp. Every parallel phase works on fixed blocks of vertices and
// writes to positions fixed by prefix sums, so no result depends on the schedule or thread count.
#include "lfsrecon/graph/neighbourhood_graph.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cstring>
#include <cmath>
#include <limits>
#include <memory>
#include <span>
#include <string>
#include <utility>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>


#include "lfsrecon/core/error.hpp"
#include "../core/memory_layout.hpp"
#include "../core/in_range.hpp"
#include "../core/working_scale.hpp"


namespace lfsrecon {
namespace detail {
namespace {

// Vertices per work block: big enough to amortise one output buffer, small enough to balance.
constexpr std::size_t kBlock = 1024;
// How many vertices ahead the row pass prefetches the kNN row.
constexpr std::size_t kPrefetchRows = 4;
// Inputs up to this size are processed in index order and answer their few uncovered balls by
// linear scans; larger ones build the Morton grid (processing order and ball search).
constexpr std::size_t kGridMin = 4096;

// One point with its squared ball radius, 32 bytes (half a cache line). r2 is NaN for a
// degenerate sample (non-finite phi or radius), which makes every `d2 <= r2` test false.
struct alignas(32) Site {
  double x, y, z, r2;
};

inline double dist2(const Site& a, const Site& b) noexcept {
  const double dx = a.x - b.x;
  const double dy = a.y - b.y;
  const double dz = a.z - b.z;
  return dx * dx + dy * dy + dz * dz;
}

inline bool degenerate(const Site& s) noexcept { return std::isnan(s.r2); }

inline bool row_contains(std::span<const index_t> row, index_t v) noexcept {
  for (const index_t u : row) {
    if (u == v) return true;
  }
  return false;
}

template <class T>
void resize_huge(std::vector<T>& v, std::size_t n, const T& value) {
  v.clear();
  v.reserve(n);
  advise_huge_pages(v.data(), n * sizeof(T));
  v.assign(n, value);
}

// Uniform grid of 2^bits cells per axis over the bounding cube, points sorted by (Morton code of
// their cell, index) packed in one 64-bit key. Every coarser cell (a code prefix) is then one
// contiguous key range, so a ball query visits at most 3x3x3 cells of the level that fits it,
// merged into runs of consecutive codes and located through a coarse table plus galloping. The
// sorted order doubles as the processing order of the row pass (spatial order turns its random
// reads of neighbour points into cache hits). Quantisation is a monotone function of the
// coordinate, so a query box [x - R, x + R] maps to a cell range that holds every point inside it.
class MortonGrid {
 public:
  MortonGrid(const Site* sites, std::size_t n) : sites_(sites) {
    idx_bits_ = std::max(1, static_cast<int>(std::bit_width(static_cast<std::uint64_t>(n - 1))));
    bits_ = std::min(11, (63 - idx_bits_) / 3);
    struct Box {
      std::array<double, 3> lo{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
                               std::numeric_limits<double>::infinity()};
      std::array<double, 3> hi{-std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
                               -std::numeric_limits<double>::infinity()};
    };
    const Box box = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, n, 16384), Box{},
        [&](const tbb::blocked_range<std::size_t>& r, Box bx) {
          for (std::size_t i = r.begin(); i != r.end(); ++i) {
            const double p[3] = {sites[i].x, sites[i].y, sites[i].z};
            for (int d = 0; d < 3; ++d) {
              bx.lo[d] = std::min(bx.lo[d], p[d]);
              bx.hi[d] = std::max(bx.hi[d], p[d]);
            }
          }
          return bx;
        },
        [](Box x, const Box& y) {
          for (int d = 0; d < 3; ++d) {
            x.lo[d] = std::min(x.lo[d], y.lo[d]);
            x.hi[d] = std::max(x.hi[d], y.hi[d]);
          }
          return x;
        });
    lo_ = box.lo;
    double extent = 0.0;
    for (int d = 0; d < 3; ++d) extent = std::max(extent, box.hi[d] - box.lo[d]);
    cells_ = std::uint64_t{1} << bits_;
    // inv_ maps a coordinate offset to fine cells; a zero or non-finite extent puts every point
    // into cell 0 (one range, still exact: the ball filter decides).
    inv_ = (extent > 0.0 && std::isfinite(extent)) ? static_cast<double>(cells_) / extent : 0.0;
    if (!std::isfinite(inv_)) inv_ = 0.0;
    std::vector<std::uint64_t> tmp;
    resize_huge(keys_, n, std::uint64_t{0});
    resize_huge(tmp, n, std::uint64_t{0});
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        const std::uint64_t code = (spread21(cell(sites[i].x, 0)) << 2) | (spread21(cell(sites[i].y, 1)) << 1) |
                                   spread21(cell(sites[i].z, 2));
        keys_[i] = (code << idx_bits_) | static_cast<std::uint64_t>(i);
      }
    });
    // LSD radix sort on the code bits only: the keys start in index order, and every pass is
    // stable, so the result is sorted by (code, index). Chunking depends on n only.
    constexpr int kDigit = 11;
    constexpr std::size_t kBins = std::size_t{1} << kDigit;
    const std::size_t chunks = std::clamp<std::size_t>(n / 32768, 1, 64);
    const std::size_t chunk_len = (n + chunks - 1) / chunks;
    std::vector<std::uint32_t> hist(chunks * kBins);
    for (int shift = idx_bits_; shift < idx_bits_ + 3 * bits_; shift += kDigit) {
      std::fill(hist.begin(), hist.end(), 0U);
      tbb::parallel_for(std::size_t{0}, chunks, [&](std::size_t ch) {
        std::uint32_t* h = hist.data() + ch * kBins;
        const std::size_t e = std::min(n, (ch + 1) * chunk_len);
        for (std::size_t i = ch * chunk_len; i < e; ++i) ++h[(keys_[i] >> shift) & (kBins - 1)];
      });
      std::uint32_t acc = 0;
      for (std::size_t bin = 0; bin < kBins; ++bin) {
        for (std::size_t ch = 0; ch < chunks; ++ch) {
          const std::uint32_t c = hist[ch * kBins + bin];
          hist[ch * kBins + bin] = acc;
          acc += c;
        }
      }
      tbb::parallel_for(std::size_t{0}, chunks, [&](std::size_t ch) {
        std::uint32_t* h = hist.data() + ch * kBins;
        const std::size_t e = std::min(n, (ch + 1) * chunk_len);
        for (std::size_t i = ch * chunk_len; i < e; ++i) tmp[h[(keys_[i] >> shift) & (kBins - 1)]++] = keys_[i];
      });
      keys_.swap(tmp);
    }
    // Coarse table: first key position of every top-level cell (3 * top_bits_ code bits).
    top_bits_ = std::min(bits_, 5);
    top_shift_ = 3 * (bits_ - top_bits_) + idx_bits_;
    const std::size_t tops = std::size_t{1} << (3 * top_bits_);
    top_.assign(tops + 1, 0);
    for (std::size_t j = 0; j < n; ++j) ++top_[(keys_[j] >> top_shift_) + 1];
    for (std::size_t c = 0; c < tops; ++c) top_[c + 1] += top_[c];
  }

  [[nodiscard]] std::size_t size() const noexcept { return keys_.size(); }
  /// Point at position j of the Morton order.
  [[nodiscard]] index_t id(std::size_t j) const noexcept {
    return static_cast<index_t>(keys_[j] & ((std::uint64_t{1} << idx_bits_) - 1));
  }

  // Calls f(t) for every point t with d2(p, t) <= r2 (the exact formula on the same doubles).
  // radius: a bound >= sqrt(r2) with margin for rounding; may be +inf (every point).
  template <class F>
  void for_each_in_ball(const Site& p, double radius, double r2, F&& f) const {
    if (keys_.empty()) return;
    std::array<std::uint64_t, 3> lo{}, hi{};
    const double q[3] = {p.x, p.y, p.z};
    const bool all = !(radius * inv_ < static_cast<double>(cells_));
    // One fine cell of margin on each side absorbs the rounding of q -/+ radius (coordinates far
    // from the origin relative to the radius).
    for (int d = 0; d < 3; ++d) {
      const std::uint64_t l = cell(q[d] - radius, d), h = cell(q[d] + radius, d);
      lo[d] = all ? 0 : (l > 0 ? l - 1 : 0);
      hi[d] = all ? cells_ - 1 : std::min(cells_ - 1, h + 1);
    }
    int shift = 0;
    while (shift < bits_ && ((hi[0] >> shift) - (lo[0] >> shift) > 2 || (hi[1] >> shift) - (lo[1] >> shift) > 2 ||
                             (hi[2] >> shift) - (lo[2] >> shift) > 2)) {
      ++shift;
    }
    std::array<std::uint64_t, 27> prefixes{};
    std::size_t m = 0;
    for (std::uint64_t cx = lo[0] >> shift; cx <= hi[0] >> shift; ++cx) {
      for (std::uint64_t cy = lo[1] >> shift; cy <= hi[1] >> shift; ++cy) {
        for (std::uint64_t cz = lo[2] >> shift; cz <= hi[2] >> shift; ++cz) {
          prefixes[m++] = (spread21(cx) << 2) | (spread21(cy) << 1) | spread21(cz);
        }
      }
    }
    std::sort(prefixes.begin(), prefixes.begin() + static_cast<std::ptrdiff_t>(m));
    const int low_bits = 3 * shift + idx_bits_;
    const std::size_t n = keys_.size();
    std::size_t pos = 0;
    for (std::size_t a = 0; a < m;) {
      std::size_t e = a + 1;
      while (e < m && prefixes[e] == prefixes[e - 1] + 1) ++e;  // consecutive codes: one key range
      const std::uint64_t first = prefixes[a] << low_bits;
      const std::uint64_t last = ((prefixes[e - 1] + 1) << low_bits) - 1;  // no overflow: 3*bits + idx_bits <= 63
      // Start no earlier than the range's top-level cell, gallop forward, then binary search.
      pos = std::max<std::size_t>(pos, top_[first >> top_shift_]);
      std::size_t step = 1, lo_pos = pos;
      while (pos + step < n && keys_[pos + step] < first) {
        lo_pos = pos + step;
        step *= 2;
      }
      pos = static_cast<std::size_t>(
          std::lower_bound(keys_.begin() + static_cast<std::ptrdiff_t>(lo_pos),
                           keys_.begin() + static_cast<std::ptrdiff_t>(std::min(n, pos + step + 1)), first) -
          keys_.begin());
      const std::uint64_t mask = (std::uint64_t{1} << idx_bits_) - 1;
      for (; pos < n && keys_[pos] <= last; ++pos) {
        const auto t = static_cast<index_t>(keys_[pos] & mask);
        if (dist2(p, sites_[t]) <= r2) f(t);
      }
      a = e;
    }
  }

 private:
  [[nodiscard]] std::uint64_t cell(double v, int d) const noexcept {
    const double c = (v - lo_[d]) * inv_;
    if (!(c > 0.0)) return 0;  // below the box, or NaN from inf * 0
    if (c >= static_cast<double>(cells_)) return cells_ - 1;
    return static_cast<std::uint64_t>(c);
  }

  const Site* sites_;
  std::vector<std::uint64_t> keys_;
  std::vector<std::uint32_t> top_;
  int top_bits_ = 0;
  int top_shift_ = 0;
  std::array<double, 3> lo_{};
  double inv_ = 0.0;
  std::uint64_t cells_ = 1;
  int bits_ = 0;
  int idx_bits_ = 1;
};

// Sorts m <= 16 ids ascending without data-dependent branches (insertion sort mispredicts about
// once per element on these random ids): each id goes to its rank, the number of smaller ids;
// padding is the largest value and never counts. Returns false when two ids are equal.
inline bool sort_small(index_t* v, std::size_t m) noexcept {
  alignas(64) index_t a[16];
  alignas(64) index_t sorted[16];
  for (std::size_t i = 0; i < 16; ++i) a[i] = i < m ? v[i] : invalid_index;
  std::size_t rank_sum = 0;
  for (std::size_t i = 0; i < m; ++i) {
    std::uint32_t r = 0;
    for (std::size_t j = 0; j < 16; ++j) r += a[j] < a[i] ? 1U : 0U;
    sorted[r] = a[i];
    rank_sum += r;
  }
  std::copy_n(sorted, m, v);
  return rank_sum == m * (m - 1) / 2;  // ranks are a permutation of 0..m-1 iff the ids are distinct
}

// Lowest index i in [0, n) with bad(i), or n; parallel, schedule-independent.
template <class Pred>
std::size_t first_bad(std::size_t n, std::size_t grain, Pred&& bad) {
  return tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, grain), n,
      [&](const tbb::blocked_range<std::size_t>& r, std::size_t best) {
        for (std::size_t i = r.begin(); i != r.end() && i < best; ++i) {
          if (bad(i)) return i;
        }
        return best;
      },
      [](std::size_t a, std::size_t b) { return std::min(a, b); });
}

// Per work block (a range of the processing order): the vertices whose ball the row does not
// hold, their ball members outside the row (lists in `pending` order, sizes in ball_count), and
// the one-sided pairs found by the block.
struct BlockOut {
  std::vector<index_t> pending;
  std::vector<index_t> ball;
  std::vector<std::uint32_t> ball_count;
  std::vector<std::pair<index_t, index_t>> extras;  // (row, neighbour): pairs the row's own vertex cannot see
  bool reach_mismatch = false;
};

}  // namespace
}  // namespace detail

namespace {

NeighbourhoodGraph neighbourhood_graph_impl(const PointView& points, std::span<const double> phi, const KnnResult* knn,
                                            const NeighbourhoodGraphOptions& options, bool check_scale) {
  using namespace detail;
  const std::size_t n = points.size();
  if (phi.size() != n) {
    throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: phi has " + std::to_string(phi.size()) +
                                                 " values for " + std::to_string(n) + " points");
  }
  if (!(options.c > 0.0) || !std::isfinite(options.c)) {
    throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: option c must be a positive finite number");
  }
  if (n >= static_cast<std::size_t>(invalid_index)) {
    throw Error(ErrorCode::resource, "neighbourhood_graph: more points than index_t can address");
  }
  if (const int e = check_scale ? working_scale_exponent(points) : 0; e != 0) {
    // Squared radii would overflow (every pair an edge: inf <= inf) or underflow (core/working_scale.hpp):
    // the graph of an exactly scaled copy, φ and the rows' distances scaled with it.
    const std::vector<double> xyz = scaled_copy(points, e);
    std::vector<double> scaled_phi(phi.begin(), phi.end());
    for (double& v : scaled_phi) v = std::ldexp(v, -e);
    if (knn == nullptr) return neighbourhood_graph_impl(PointView(xyz.data(), n), scaled_phi, nullptr, options, false);
    const KnnResult scaled_knn = rescaled_knn(*knn, xyz);
    return neighbourhood_graph_impl(PointView(xyz.data(), n), scaled_phi, &scaled_knn, options, false);
  }
  if (knn != nullptr && knn->k == 0) knn = nullptr;
  if (knn != nullptr && (knn->size() != n || (!knn->dist2.empty() && knn->dist2.size() != knn->indices.size()))) {
    throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: knn has " + std::to_string(knn->size()) +
                                                 " rows for " + std::to_string(n) + " points");
  }
  if (options.rule == EdgeRule::mutual && knn == nullptr) {
    throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: rule mutual needs the kNN lists");
  }

  NeighbourhoodGraph result;
  auto& diag = result.diagnostics;
  CsrGraph& g = result.graph;
  if (n == 0) {
    g.offsets.assign(1, 0);
    return result;
  }
  const std::size_t k = knn != nullptr ? knn->k : 0;

  // Points widened to double with their squared radius, packed per point.
  const std::unique_ptr<Site[]> sites_buf(new Site[n]);
  Site* const sites = sites_buf.get();
  advise_huge_pages(sites, n * sizeof(Site));
  const bool packed_f64 = points.scalar_type() == ScalarType::f64 && points.stride_bytes() == 3 * sizeof(double);
  const double* raw = packed_f64 ? static_cast<const double*>(points.data()) : nullptr;
  const double c = options.c;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      Site& s = sites[i];
      if (raw != nullptr) {
        s.x = raw[3 * i];
        s.y = raw[3 * i + 1];
        s.z = raw[3 * i + 2];
      } else {
        s.x = points.coord(i, 0);
        s.y = points.coord(i, 1);
        s.z = points.coord(i, 2);
      }
      const double radius = c * phi[i];
      s.r2 = (std::isfinite(phi[i]) && std::isfinite(radius)) ? radius * radius : std::numeric_limits<double>::quiet_NaN();
    }
  });
  // reach2[s]: squared distance of row(s)'s last entry as the kNN result states it (+inf for a
  // padded row); verified against the exact formula when row s is processed.
  std::vector<double> reach2;
  if (knn != nullptr) {
    reach2.reserve(n);
    advise_huge_pages(reach2.data(), n * sizeof(double));
    reach2.resize(n);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      if (!knn->dist2.empty()) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) reach2[i] = knn->dist2[i * k + k - 1];
      } else {
        // Rows without distances: the reach from the points, by the kNN contract's formula.
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          const index_t last = knn->indices[i * k + k - 1];
          reach2[i] = last == invalid_index ? std::numeric_limits<double>::infinity()
                      : last < n            ? dist2(sites[i], sites[last])
                                            : std::numeric_limits<double>::quiet_NaN();
        }
      }
    });
  }
  const std::size_t bad_point = first_bad(n, 8192, [&](std::size_t i) {
    return !std::isfinite(sites[i].x) || !std::isfinite(sites[i].y) || !std::isfinite(sites[i].z) || phi[i] < 0.0;
  });
  if (bad_point < n) {
    const Site& s = sites[bad_point];
    if (!std::isfinite(s.x) || !std::isfinite(s.y) || !std::isfinite(s.z)) {
      throw Error(ErrorCode::invalid_argument,
                  "neighbourhood_graph: point " + std::to_string(bad_point) + " has a non-finite coordinate");
    }
    throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: phi[" + std::to_string(bad_point) + "] is negative");
  }
  if (knn != nullptr) {
    const std::size_t bad_entry = first_bad(n * k, 65536, [&](std::size_t e) {
      const index_t j = knn->indices[e];
      return j != invalid_index && j >= n;
    });
    if (bad_entry < n * k) {
      throw Error(ErrorCode::invalid_argument, "neighbourhood_graph: knn row " + std::to_string(bad_entry / k) +
                                                   " names point " + std::to_string(knn->indices[bad_entry]) + " >= n");
    }
  }

  // Processing order: Morton order when the grid pays off (it also answers the balls), else index order.
  std::unique_ptr<MortonGrid> grid;
  if (n > kGridMin) grid = std::make_unique<MortonGrid>(sites, n);
  auto vertex_at = [&](std::size_t j) -> std::size_t { return grid ? grid->id(j) : j; };

  // Candidates C(s) = row(s) u ball(s). Vertex s keeps t in C(s) when the rule holds; the rules are
  // symmetric, so the edge is in both rows whenever t in C(s) and s in C(t). The only other case is
  // rule max with d2 <= r2(s), d2 > r2(t) and s not in row(t): then s is not in C(t) (not in its
  // ball either), and s records the pair (t, s) as an extra for row t. s is in row(t) when d2 <
  // reach2(t), the squared distance of row(t)'s last entry (exact kNN rows hold every point closer
  // than that); otherwise row(t) is searched. Rules min and mutual never need extras (the endpoints
  // lie in each other's ball, resp. row). Row members are recorded as a bit mask over the row (no
  // copy of the ids); ball members outside the row, found later, in per-block lists.
  enum : unsigned char { kDegenerate = 0, kSearch = 1, kRow = 2 };
  const EdgeRule rule = options.rule;
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  const std::size_t words = (k + 31) / 32;  // mask words per row
  std::vector<unsigned char> how(n);
  std::vector<std::uint32_t> count(n, 0);
  std::vector<std::uint32_t> mask;
  if (words > 0) resize_huge(mask, n * words, std::uint32_t{0});
  std::vector<BlockOut> out(blocks);

  // Decides the candidate t of s; true when t joins row s. May record an extra.
  auto consider = [&](BlockOut& bo, std::size_t s, index_t t, bool from_row, bool trust_reach) {
    if (t == s) return false;
    const Site& ps = sites[s];
    const Site& pt = sites[t];
    if (degenerate(pt)) return false;
    const double d2 = dist2(ps, pt);
    const bool in_s = d2 <= ps.r2, in_t = d2 <= pt.r2;
    switch (rule) {
      case EdgeRule::min:
        return in_s && in_t;
      case EdgeRule::mutual:
        return (in_s || in_t) && from_row && row_contains(knn->neighbours(t), static_cast<index_t>(s));
      case EdgeRule::max:
        break;
    }
    if (!in_s && !in_t) return false;
    if (!in_t && (knn == nullptr || !((trust_reach && d2 < reach2[t]) ||
                                      row_contains(knn->neighbours(t), static_cast<index_t>(s))))) {
      bo.extras.emplace_back(t, static_cast<index_t>(s));
    }
    return true;
  };

  // Row pass: every row candidate decided once, coverage found from the row's last entry.
  auto row_pass = [&](bool trust_reach) {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks, 1), [&](const tbb::blocked_range<std::size_t>& br) {
      for (std::size_t b = br.begin(); b != br.end(); ++b) {
        BlockOut& bo = out[b];
        bo = BlockOut{};
        const std::size_t begin = b * kBlock, end = std::min(n, begin + kBlock);
        for (std::size_t j = begin; j < end; ++j) {
          const std::size_t s = vertex_at(j);
          if (knn != nullptr && j + kPrefetchRows < end) __builtin_prefetch(knn->indices.data() + vertex_at(j + kPrefetchRows) * k);
          if (degenerate(sites[s])) {
            how[s] = kDegenerate;
            continue;
          }
          if (knn == nullptr) {
            how[s] = kSearch;
            bo.pending.push_back(static_cast<index_t>(s));
            continue;
          }
          const auto row = knn->neighbours(s);
          std::uint32_t* m = mask.data() + s * words;
          std::uint32_t c_s = 0;
          for (std::size_t i = 0; i < k && row[i] != invalid_index; ++i) {
            if (consider(bo, s, row[i], true, trust_reach)) {
              m[i >> 5] |= std::uint32_t{1} << (i & 31);
              ++c_s;
            }
          }
          count[s] = c_s;
          // The row holds the whole ball when its last entry lies strictly outside (every point
          // not in the row is at least that far) or when it is padded (it holds all other points);
          // "strictly" because points tied with the last entry may be missing from the row. The
          // exact reach is also checked against the kNN distance that other rows rely on.
          const index_t last = row[k - 1];
          const double reach = last == invalid_index ? std::numeric_limits<double>::infinity() : dist2(sites[s], sites[last]);
          if (std::memcmp(&reach, &reach2[s], sizeof reach) != 0) bo.reach_mismatch = true;
          if (reach > sites[s].r2) {
            how[s] = kRow;
          } else {
            how[s] = kSearch;
            bo.pending.push_back(static_cast<index_t>(s));
          }
        }
      }
    });
  };
  row_pass(true);
  bool mismatch = false;
  for (const BlockOut& bo : out) mismatch = mismatch || bo.reach_mismatch;
  if (mismatch) {
    // The kNN distances are not those of these points: redo without the reach shortcut (exact either way).
    std::fill(mask.begin(), mask.end(), 0U);
    row_pass(false);
  }
  for (std::size_t i = 0; i < n; ++i) {
    diag.degenerate += how[i] == kDegenerate ? 1 : 0;
    diag.queries_from_knn += how[i] == kRow ? 1 : 0;
    diag.queries_from_tree += how[i] == kSearch ? 1 : 0;
  }

  // Ball pass for the vertices whose row does not hold their ball (the grid, or a linear scan for
  // small inputs). Row members were decided above and are skipped here.
  if (diag.queries_from_tree > 0) {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks, 1), [&](const tbb::blocked_range<std::size_t>& br) {
      for (std::size_t b = br.begin(); b != br.end(); ++b) {
        BlockOut& bo = out[b];
        bo.ball_count.resize(bo.pending.size());
        for (std::size_t q = 0; q < bo.pending.size(); ++q) {
          const std::size_t s = bo.pending[q];
          const Site& ps = sites[s];
          const auto row = knn != nullptr ? knn->neighbours(s) : std::span<const index_t>();
          const std::size_t first = bo.ball.size();
          auto ball = [&](index_t t) {
            if (!row_contains(row, t) && consider(bo, s, t, false, !mismatch)) bo.ball.push_back(t);
          };
          if (grid) {
            // Inflated: the cell range must hold every point the exact test accepts.
            grid->for_each_in_ball(ps, std::sqrt(ps.r2) * (1.0 + 1e-9) + 1e-300, ps.r2, ball);
          } else {
            for (std::size_t t = 0; t < n; ++t) {
              if (dist2(ps, sites[t]) <= ps.r2) ball(static_cast<index_t>(t));
            }
          }
          std::sort(bo.ball.begin() + static_cast<std::ptrdiff_t>(first), bo.ball.end());
          bo.ball_count[q] = static_cast<std::uint32_t>(bo.ball.size() - first);
          count[s] += bo.ball_count[q];
        }
      }
    });
  }

  // Ball lists by vertex: (vertex, first, length) into the concatenation of the blocks' lists.
  struct BallRef {
    index_t s;
    std::uint32_t len;
    std::uint64_t first;
    bool operator<(const BallRef& o) const noexcept { return s < o.s; }
  };
  std::vector<BallRef> balls;
  std::vector<index_t> ball_ids;
  std::vector<std::pair<index_t, index_t>> extras;
  {
    std::size_t n_pending = 0, n_ball = 0, n_extra = 0;
    for (const BlockOut& bo : out) {
      n_pending += bo.pending.size();
      n_ball += bo.ball.size();
      n_extra += bo.extras.size();
    }
    balls.reserve(n_pending);
    ball_ids.reserve(n_ball);
    extras.reserve(n_extra);
    for (BlockOut& bo : out) {
      std::uint64_t at = ball_ids.size();
      for (std::size_t q = 0; q < bo.pending.size(); ++q) {
        balls.push_back(BallRef{bo.pending[q], bo.ball_count[q], at});
        at += bo.ball_count[q];
      }
      ball_ids.insert(ball_ids.end(), bo.ball.begin(), bo.ball.end());
      extras.insert(extras.end(), bo.extras.begin(), bo.extras.end());
      bo = BlockOut{};
    }
  }
  std::sort(balls.begin(), balls.end());  // vertices are unique
  // Pairs are unique (each is recorded only by its second vertex), so any sort gives one order.
  tbb::parallel_sort(extras.begin(), extras.end());
  std::vector<std::uint64_t> extra_off;  // extra_off[s]: first extra of row s (n + 1 entries)
  if (!extras.empty()) {
    extra_off.assign(n + 1, 0);
    for (const auto& e : extras) ++extra_off[e.first + 1];
    for (std::size_t s = 0; s < n; ++s) extra_off[s + 1] += extra_off[s];
  }

  // Offsets, then every row written once in index order: row members from the mask and ball
  // members, sorted, merged with the extras (all three disjoint).
  resize_huge(g.offsets, n + 1, std::uint64_t{0});
  {
    std::uint64_t acc = 0;
    for (std::size_t s = 0; s < n; ++s) {
      g.offsets[s] = acc;
      acc += count[s];
      if (!extras.empty()) acc += extra_off[s + 1] - extra_off[s];
    }
    g.offsets[n] = acc;
  }
  resize_huge(g.neighbours, static_cast<std::size_t>(g.offsets[n]), index_t{0});
  std::vector<std::size_t> repeated(blocks, std::numeric_limits<std::size_t>::max());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks, 1), [&](const tbb::blocked_range<std::size_t>& br) {
    std::vector<index_t> tmp;
    for (std::size_t b = br.begin(); b != br.end(); ++b) {
      const std::size_t begin = b * kBlock, end = std::min(n, begin + kBlock);
      auto ref = std::lower_bound(balls.begin(), balls.end(), BallRef{static_cast<index_t>(begin), 0, 0});
      for (std::size_t s = begin; s < end; ++s) {
        index_t* dst = g.neighbours.data() + g.offsets[s];
        index_t* own = dst;
        if (how[s] != kDegenerate && knn != nullptr) {
          const auto row = knn->neighbours(s);
          const std::uint32_t* m = mask.data() + s * words;
          for (std::size_t w = 0; w < words; ++w) {
            for (std::uint32_t bits = m[w]; bits != 0; bits &= bits - 1) {
              *own++ = row[32 * w + static_cast<std::size_t>(std::countr_zero(bits))];
            }
          }
        }
        if (ref != balls.end() && ref->s == s) {
          own = std::copy_n(ball_ids.begin() + static_cast<std::ptrdiff_t>(ref->first), ref->len, own);
          ++ref;
        }
        const auto len = static_cast<std::size_t>(own - dst);
        bool distinct = true;
        if (len <= 16) {
          distinct = sort_small(dst, len);
        } else {
          std::sort(dst, own);
          distinct = std::adjacent_find(dst, own) == own;
        }
        if (!distinct) repeated[b] = std::min(repeated[b], s);
        if (!extras.empty() && extra_off[s + 1] > extra_off[s]) {
          // Merge: the row's tail is free for exactly the extras.
          tmp.assign(dst, own);
          auto x0 = extras.begin() + static_cast<std::ptrdiff_t>(extra_off[s]);
          auto x1 = extras.begin() + static_cast<std::ptrdiff_t>(extra_off[s + 1]);
          auto a = tmp.begin();
          index_t* p = dst;
          while (a != tmp.end() && x0 != x1) *p++ = (*a < x0->second) ? *a++ : (x0++)->second;
          p = std::copy(a, tmp.end(), p);
          for (; x0 != x1; ++x0) *p++ = x0->second;
        }
      }
    }
  });
  const std::size_t first_repeated = *std::min_element(repeated.begin(), repeated.end());
  if (first_repeated != std::numeric_limits<std::size_t>::max()) {
    throw Error(ErrorCode::invalid_argument,
                "neighbourhood_graph: knn row " + std::to_string(first_repeated) + " names the same point twice");
  }

  diag.edges = g.edge_count();
  diag.mean_degree = static_cast<double>(g.neighbours.size()) / static_cast<double>(n);
  for (std::size_t s = 0; s < n; ++s) {
    const std::size_t d = g.degree(s);
    diag.max_degree = std::max(diag.max_degree, d);
    if (d == 0) ++diag.isolated;
  }
  return result;
}

}  // namespace

NeighbourhoodGraph neighbourhood_graph(const PointView& points, std::span<const double> phi, const KnnResult* knn,
                                       const NeighbourhoodGraphOptions& options) {
  return neighbourhood_graph_impl(points, phi, knn, options, true);
}

NeighbourhoodGraph detail::neighbourhood_graph_in_range(const PointView& points, std::span<const double> phi,
                                                        const KnnResult* knn, const NeighbourhoodGraphOptions& options) {
  return neighbourhood_graph_impl(points, phi, knn, options, false);
}

}  // namespace lfsrecon
