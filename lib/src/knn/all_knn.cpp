// all_knn: validates the input once and dispatches to the chosen exact kNN method (both return
// the same bytes, see lfsrecon/knn/knn.hpp). Thread-safety: reentrant; runs in the caller's arena.
#include "lfsrecon/knn/knn.hpp"

#include "knn_internal.hpp"
#include "lfsrecon/knn/knn_kdtree.hpp"
#include "lfsrecon/knn/knn_wspd.hpp"

namespace lfsrecon {

KnnResult all_knn(const PointView& points, const KnnOptions& options) {
  detail::check_knn_input(points, "all_knn");
  switch (options.method) {
    case KnnMethod::kdtree: {
      KnnKdtreeOptions o;
      o.k = options.k;
      return knn_kdtree(points, o);
    }
    case KnnMethod::wspd:
    default: {
      KnnWspdOptions o;
      o.k = options.k;
      return knn_wspd(points, o);
    }
  }
}

}  // namespace lfsrecon
