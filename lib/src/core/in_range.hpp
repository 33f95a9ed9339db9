// Internal: the stage entry points without their working-scale check (core/working_scale.hpp),
// for callers whose points are known to lie in the working range - reconstruct, which checks once
// and scales its working copy, and clean_points, which runs the kNN on what it checked. Each
// stage's own check is a full pass over the points (~110 instructions per point; five of them were
// 2% of a reconstruction's instructions). Same contracts and results as the public functions on
// such points. Not installed.
#pragma once
#include <span>

#include "lfsrecon/clean/clean_points.hpp"
#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/graph/neighbourhood_graph.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/knn/knn_kdtree.hpp"
#include "lfsrecon/knn/knn_wspd.hpp"
#include "lfsrecon/lfs/estimate_lfs.hpp"

namespace lfsrecon::detail {

KnnResult knn_wspd_in_range(const PointView& points, const KnnWspdOptions& options);
KnnResult knn_kdtree_in_range(const PointView& points, const KnnKdtreeOptions& options);
KnnResult all_knn_in_range(const PointView& points, const KnnOptions& options);
CleanResult clean_points_in_range(const PointView& points, const KnnOptions& knn_options, const CleanOptions& options);
NeighbourhoodGraph neighbourhood_graph_in_range(const PointView& points, std::span<const double> phi, const KnnResult* knn,
                                                const NeighbourhoodGraphOptions& options);
LfsResult estimate_lfs_in_range(const PointView& points, const KnnResult& knn, const LfsOptions& options);

}  // namespace lfsrecon::detail
