// all_knn: validates the input once and dispatches to the chosen exact kNN method (both return
// the same bytes, see lfsrecon/knn/knn.hpp). Thread-safety: reentrant; runs in the caller's arena.
#include "lfsrecon/knn/knn.hpp"

#include "../core/in_range.hpp"
#include "knn_internal.hpp"
#include "lfsrecon/knn/knn_kdtree.hpp"
#include "lfsrecon/knn/knn_wspd.hpp"

namespace lfsrecon {
namespace {

KnnResult all_knn_impl(const PointView& points, const KnnOptions& options, bool check_scale) {
  detail::check_knn_input(points, "all_knn");
  switch (options.method) {
    case KnnMethod::kdtree: {
      KnnKdtreeOptions o;
      o.k = options.k;
      return check_scale ? knn_kdtree(points, o) : detail::knn_kdtree_in_range(points, o);
    }
    case KnnMethod::wspd:
    default: {
      KnnWspdOptions o;
      o.k = options.k;
      return check_scale ? knn_wspd(points, o) : detail::knn_wspd_in_range(points, o);
    }
  }
}

}  // namespace

KnnResult all_knn(const PointView& points, const KnnOptions& options) { return all_knn_impl(points, options, true); }

KnnResult detail::all_knn_in_range(const PointView& points, const KnnOptions& options) {
  return all_knn_impl(points, options, false);
}

}  // namespace lfsrecon
