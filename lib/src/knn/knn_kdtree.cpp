// knn_kdtree: exact all-kNN with nanoflann 1.4.3 (contract in lfsrecon/knn/knn.hpp, design in
// lfsrecon/knn/knn_kdtree.hpp). Why the spare-neighbour test is sufficient: nanoflann's kNN search
// is exact up to the rounding of its incremental box distance, so any point it misses has a
// computed distance above (final worst - rounding error). When the spare (k+2-th) distance exceeds
// the k-th by a relative 1e-9 (far above that error), every point at distance <= the k-th was
// returned and sorting by (dist2, index) gives the contract's row. Otherwise a radius query with
// an inflated pruning radius collects all points at distance <= the k-th. Points at distance 0
// are never pruned (the incremental distance stays exactly 0 on the query's own path).
// Thread-safety: the tree is built once, then queried concurrently (const, allocation-free in
// nanoflann); per-thread scratch lives in enumerable_thread_specific.
#include "lfsrecon/knn/knn_kdtree.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <nanoflann.hpp>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "../core/in_range.hpp"
#include "../core/working_scale.hpp"
#include "knn_internal.hpp"
#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/spatial_order.hpp"

namespace lfsrecon {
namespace detail {
namespace {

// nanoflann dataset over strided scalars of type T, read and widened to double.
template <typename T>
struct StridedAdaptor {
  const unsigned char* base;
  std::size_t stride;
  std::size_t n;
  [[nodiscard]] std::size_t kdtree_get_point_count() const noexcept { return n; }
  [[nodiscard]] double kdtree_get_pt(std::uint32_t i, std::size_t d) const noexcept {
    T v;
    std::memcpy(&v, base + static_cast<std::size_t>(i) * stride + d * sizeof(T), sizeof v);
    return static_cast<double>(v);
  }
  template <class Bbox>
  bool kdtree_get_bbox(Bbox& /*bb*/) const noexcept {
    return false;
  }
};

template <typename Adaptor>
using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, Adaptor, double, std::uint32_t>,
                                                   Adaptor, 3, std::uint32_t>;

using Candidate = std::pair<double, index_t>;  // (dist2, input index): lexicographic = contract order

struct QueryScratch {
  std::vector<std::uint32_t> idx;
  std::vector<double> d2;
  std::vector<Candidate> cand;
};

// Result set for the tie fallback: keeps every point with distance <= limit, prunes with `prune`.
template <typename Map>
struct TieCollector {
  double limit;
  double prune;
  std::uint32_t self;
  const Map* map;
  std::vector<Candidate>* out;
  [[nodiscard]] std::size_t size() const noexcept { return out->size(); }
  [[nodiscard]] bool full() const noexcept { return true; }
  bool addPoint(double dist, std::uint32_t index) {
    if (dist <= limit && index != self) out->emplace_back(dist, (*map)(index));
    return true;
  }
  [[nodiscard]] double worstDist() const noexcept { return prune; }
};

struct Identity {
  index_t operator()(std::uint32_t i) const noexcept { return i; }
};
struct Lookup {
  const index_t* order;
  index_t operator()(std::uint32_t i) const noexcept { return order[i]; }
};

// Writes the row of tree point `self` (query q) to out_i/out_d (k entries, pre-padded).
template <typename Tree, typename Map>
void query_one(const Tree& tree, std::size_t n, std::size_t k, std::uint32_t self, const double* q, const Map& map,
               QueryScratch& s, index_t* out_i, double* out_d) {
  const std::size_t want = std::min(k + 2, n);
  s.idx.resize(k + 2);
  s.d2.resize(k + 2);
  const std::size_t got = tree.knnSearch(q, want, s.idx.data(), s.d2.data());
  s.cand.clear();
  double dmax = 0;
  for (std::size_t i = 0; i < got; ++i) {
    dmax = std::max(dmax, s.d2[i]);
    if (s.idx[i] != self) s.cand.emplace_back(s.d2[i], map(s.idx[i]));
  }
  std::sort(s.cand.begin(), s.cand.end());
  if (got < n && s.cand.size() >= k) {
    const double dk = s.cand[k - 1].first;
    if (!(dmax > dk * (1 + 1e-9))) {
      s.cand.clear();
      TieCollector<Map> ties{dk, std::max(dk * (1 + 1e-9), std::nextafter(dk, knn_inf)), self, &map, &s.cand};
      tree.findNeighbors(ties, q, nanoflann::SearchParams());
      std::sort(s.cand.begin(), s.cand.end());
    }
  }
  const std::size_t take = std::min(k, s.cand.size());
  for (std::size_t j = 0; j < take; ++j) out_d[j] = s.cand[j].first, out_i[j] = s.cand[j].second;
}

template <typename T>
KnnResult kdtree_impl(const PointView& points, const KnnKdtreeOptions& options) {
  const std::size_t n = points.size(), k = options.k;
  KnnResult result = make_knn_result(n, k);
  if (n < 2) return result;
  const auto* base = static_cast<const unsigned char*>(points.data());
  const std::size_t stride = points.stride_bytes();
  tbb::enumerable_thread_specific<QueryScratch> scratch;
  index_t* out_i = result.indices.data();
  double* out_d = result.dist2.data();
  const nanoflann::KDTreeSingleIndexAdaptorParams params(options.leaf_max_size);

  if (!options.morton_order) {
    using Adaptor = StridedAdaptor<T>;
    const Adaptor adaptor{base, stride, n};
    const KdTree<Adaptor> tree(3, adaptor, params);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 512), [&](const tbb::blocked_range<std::size_t>& r) {
      QueryScratch& s = scratch.local();
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        const double q[3] = {view_coord<T>(base, stride, i, 0), view_coord<T>(base, stride, i, 1),
                             view_coord<T>(base, stride, i, 2)};
        query_one(tree, n, k, static_cast<std::uint32_t>(i), q, Identity{}, s, out_i + i * k, out_d + i * k);
      }
    });
    return result;
  }

  // Morton order (spatial_order: the Z-order curve of the bounding cube, ties by coordinates).
  const std::vector<index_t> order = spatial_order(points);
  std::vector<double> sorted(3 * n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const index_t src = order[i];
      for (int d = 0; d < 3; ++d) sorted[3 * i + d] = view_coord<T>(base, stride, src, d);
    }
  });

  using Adaptor = StridedAdaptor<double>;
  const Adaptor adaptor{reinterpret_cast<const unsigned char*>(sorted.data()), 3 * sizeof(double), n};
  const KdTree<Adaptor> tree(3, adaptor, params);
  const Lookup map{order.data()};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 512), [&](const tbb::blocked_range<std::size_t>& r) {
    QueryScratch& s = scratch.local();
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const std::size_t row = static_cast<std::size_t>(order[i]) * k;
      query_one(tree, n, k, static_cast<std::uint32_t>(i), sorted.data() + 3 * i, map, s, out_i + row, out_d + row);
    }
  });
  return result;
}

}  // namespace
}  // namespace detail

namespace {

KnnResult knn_kdtree_impl(const PointView& points, const KnnKdtreeOptions& options, bool check_scale) {
  if (options.leaf_max_size == 0) throw Error(ErrorCode::invalid_argument, "knn_kdtree: leaf_max_size must be >= 1");
  detail::check_knn_input(points, "knn_kdtree");
  if (options.k == 0) return KnnResult{};
  if (const int e = check_scale ? detail::working_scale_exponent(points) : 0; e != 0) {  // as in knn_wspd
    const std::vector<double> xyz = detail::scaled_copy(points, e);
    KnnResult r = knn_kdtree_impl(PointView(xyz.data(), points.size()), options, false);
    for (double& d : r.dist2) d = std::ldexp(d, 2 * e);
    return r;
  }
  if (points.scalar_type() == ScalarType::f32) return detail::kdtree_impl<float>(points, options);
  return detail::kdtree_impl<double>(points, options);
}

}  // namespace

KnnResult knn_kdtree(const PointView& points, const KnnKdtreeOptions& options) { return knn_kdtree_impl(points, options, true); }

KnnResult detail::knn_kdtree_in_range(const PointView& points, const KnnKdtreeOptions& options) {
  return knn_kdtree_impl(points, options, false);
}

}  // namespace lfsrecon
