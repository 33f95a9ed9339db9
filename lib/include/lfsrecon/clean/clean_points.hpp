// Cleaning of a point sample before the reconstruction's stages see it: coincident and
// near-coincident points are merged into one representative each, and outliers (points that are
// not a sample of any surface the rest of the sample describes) are flagged. Both are excluded
// from the mesh by reconstruct(); this header only decides which points they are.
//
// Contract:
//  * exact_duplicates: points with bit-identical coordinates (after -0 -> +0) form one class; its
//    representative is the smallest index of the class (the members are indistinguishable, so
//    this is a relabelling only: a shuffled input gives the same classes and positions).
//  * near_duplicates: from a kNN of points without exact duplicates, points closer than the
//    tolerance of DuplicateOptions to one another (transitively) form one class; its
//    representative is the member with the lexicographically smallest (x, y, z) - a function of
//    the coordinates, not of the input order.
//  * find_outliers: per point a flag from its kNN row (criterion and its justification in
//    clean_points.cpp): isolated (k-th-neighbour distance far larger than the smallest within a
//    few hops, or its row to one side and (almost) none of its members having it within their own
//    k-th-neighbour distance: beside a denser sheet) or off-surface (far from the plane of its
//    neighbours compared with their own thickness, or far from the planes of most of its
//    neighbours' own neighbourhoods).
//  * clean_points chains them: exact duplicates out, kNN, near duplicates and outliers out; after
//    a removal the kNN of the rest is recomputed and outliers searched again (at most
//    OutlierOptions::rounds rounds). Its kNN rows index `kept`. Clean input costs one kNN pass.
//  * Input must be finite (non-finite points are the caller's to remove, as for all_knn).
//  * Deterministic: the same bytes for any thread count (per-point work is independent; the only
//    shared structure, the duplicate hash table, ends in a state that does not depend on arrival
//    order, and class merging is sequential over a sorted candidate list).
// Complexity: exact_duplicates O(n) expected (one hash-table pass; a second pass only when some
// point has a twin), memory 8 bytes x 2n to 4n (table) + 4n. near_duplicates O(n k) scan, O(m k α) for
// the m candidates. find_outliers O(n k (hops + 1)) time plus k plane fits for each point whose own
// plane had to be fitted (neighbours not around it: boundary, off-surface), O(n) memory. clean_points: those plus
// one kNN per round that removed something (at most rounds + 1 in all). No allocation per point.
// Thread-safety: pure functions; run in the caller's tbb::task_arena.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/core/types.hpp"
#include "lfsrecon/knn/knn.hpp"

namespace lfsrecon {

struct DuplicateOptions {
  bool enabled = true;
  /// Near: distance <= relative_tolerance x the distance to the k-th neighbour (local spacing)...
  double relative_tolerance = 1e-6;
  /// ...or <= ulp_tolerance x eps x the largest |coordinate| of the point (a few ulps).
  double ulp_tolerance = 8;
};

struct OutlierOptions {
  bool enabled = true;
  /// Isolated: k-th-neighbour distance > isolation_ratio x the smallest one within `hops` kNN hops.
  double isolation_ratio = 3.0;
  unsigned hops = 2;
  /// ...and, unless its neighbours' median k-th distance is as far below, its neighbourhood is not
  /// a thin sheet through it: distance to their plane or their RMS thickness > sheet_tolerance x r.
  double sheet_tolerance = 0.1;
  /// Off-surface: distance to the neighbours' PCA plane > residual_sigmas x their RMS distance to
  /// it + residual_spacing x the point's k-th-neighbour distance.
  double residual_sigmas = 4.0;
  double residual_spacing = 0.25;
  /// ...or, for a point its own plane keeps: off the planes of more than vote_fraction of its
  /// unflagged neighbours by the same bound (their thickness, the larger of the two r). >= 1: no vote.
  double vote_fraction = 0.75;
  /// Beside a denser sheet (isolated): its neighbours' centroid farther than r/2 from it (one side)
  /// and at most beside_fraction of them have it within their own k-th-neighbour distance (1/16:
  /// two outliers side by side count each other). Needs k >= 8; < 0: off. Off by default: it
  /// catches synthetic outliers lying in a surface's plane past its boundary, but on real scans it
  /// also takes points that lie on the surface (clean_points.cpp has the figures).
  double beside_fraction = -1;
  /// Detection rounds (clean_points): after a round that removed points, the kNN of the rest is
  /// recomputed and the criteria applied again, since outliers hide one another.
  unsigned rounds = 3;
};

struct CleanOptions {
  DuplicateOptions duplicates{};
  OutlierOptions outliers{};
};

/// Equivalence classes of points. `representative` is empty when every point is its own class
/// (the common case: nothing allocated), else has one entry per point, == i for representatives.
struct DuplicateClasses {
  std::vector<index_t> representative;
  std::size_t duplicates = 0;  ///< points that are not their class's representative
};

/// Classes of bit-identical points (-0 == +0). Throws Error(invalid_argument) for more than 2^31 points.
DuplicateClasses exact_duplicates(const PointView& points);

/// Classes of near-coincident points, from `knn` (rows over `points`, which must hold no exact
/// duplicates). Throws Error(invalid_argument) if knn.size() != points.size().
DuplicateClasses near_duplicates(const PointView& points, const KnnResult& knn, const DuplicateOptions& options = {});

enum class OutlierKind : std::uint8_t { none = 0, isolated = 1, off_surface = 2 };

/// One OutlierKind per point (isolated wins where both hold). Empty knn rows (k == 0): all none.
std::vector<OutlierKind> find_outliers(const PointView& points, const KnnResult& knn, const OutlierOptions& options = {});

enum class PointRole : std::uint8_t { kept = 0, duplicate = 1, outlier = 2 };

struct CleanDiagnostics {
  std::size_t exact_duplicates = 0, near_duplicates = 0;
  std::size_t isolated = 0, off_surface = 0;  ///< outlier classes by the criterion their representative met
  std::size_t knn_passes = 0;                 ///< 1 on clean input, one more after each round that removed points
};

struct CleanResult {
  std::vector<PointRole> role;     ///< per input point
  std::vector<index_t> kept;       ///< input indices of the kept points, ascending
  std::vector<double> xyz;         ///< 3 x kept.size() coordinates of the kept points; empty when all are kept
  KnnResult knn;                   ///< rows over `kept` (k clamped to kept.size() - 1)
  std::size_t duplicates = 0, outliers = 0;
  CleanDiagnostics diagnostics;

  /// The kept points: a view of `xyz`, or of the input when nothing was removed.
  [[nodiscard]] PointView kept_points(const PointView& input) const {
    return xyz.empty() && kept.size() == input.size() ? input : PointView(xyz.data(), kept.size());
  }
};

/// Chains exact_duplicates, all_knn, near_duplicates and find_outliers (each skipped when disabled).
/// A class whose representative is an outlier is outlier as a whole. `knn_options.k` is clamped to
/// (points left) - 1 before each kNN pass. Throws what all_knn throws.
CleanResult clean_points(const PointView& points, const KnnOptions& knn_options, const CleanOptions& options = {});

}  // namespace lfsrecon
