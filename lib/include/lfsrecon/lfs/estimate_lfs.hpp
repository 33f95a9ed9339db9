// Step 1 of the pipeline: φ(s) ≈ ε·lfs(s) per sample by Scheffer & Vahrenhold's Algorithm 2 with
// boundary guard (pipeline.md §2.1), from the k nearest neighbours only (the "1.3" variant).
//
// Per sample s: PCA plane T̃_s of s and its k neighbours; the exact restricted Voronoi cell
// Vor(s) ∩ T̃_s (restricted_voronoi_cell.hpp); Lemma 5's angular test on the neighbour directions;
// for samples failing it, the restriction H_s (see HsMode); φ(s) = distance from s to the furthest
// vertex of the final cell.
// Contract: knn rows sorted by distance as documented in knn/knn.hpp (padding allowed); φ is in the
// units of the input; results are bit-identical for any thread count.
// Complexity: O(n k) time (a few hundred flops per point), O(n) output; no heap allocation per point.
// Thread safety: reentrant; parallel loops run in the caller's tbb arena.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/knn/knn.hpp"

namespace lfsrecon {

enum class CellStatus : std::uint8_t {
  ok,          ///< φ from the cell of the k neighbours
  cut_by_hs,   ///< the boundary restriction H_s removed part of the cell
  degenerate,  ///< fewer than 3 distinct neighbours, collinear neighbourhood, or dropped by the
               ///< second-layer guard (LfsOptions::layer_guard): φ = NaN
};

/// How H_s is built for a sample that fails Lemma 5's premise.
enum class HsMode : std::uint8_t {
  /// Default. For every angular gap wider than the threshold, bounded by neighbours g1, g2 (CCW):
  /// if the gap is < 180°, clip by the chord line through g1 and g2; otherwise (s is an extreme
  /// sample) clip by the two lines through s along g1 and g2, i.e. keep the wedge of sample
  /// directions. Rationale in estimate_lfs.cpp.
  gap_chord,
  /// pipeline.md's proposal: one line perpendicular to the bisector d of the largest gap at
  /// offset δ = hs_offset · |s q_1| from s, H_s = {x : x·d <= δ}.
  bisector_line,
};

/// How the distance from a sample failing Lemma 5 to the sample front (front_distance) is estimated.
enum class FrontEstimate : std::uint8_t {
  /// Distance to the nearest chord g1 g2 of a failing angular gap.
  chord,
  /// Mean of that chord distance and the support distance (how far s lies behind its outermost
  /// neighbour in the direction across that chord): less sensitive to which two front samples bound
  /// the gap. Measured flag precision/recall against the sample truth in estimate_lfs.cpp.
  chord_and_support,
};

struct LfsOptions {
  std::size_t k = 0;              ///< neighbours per point; 0 = every column of the KnnResult
  bool boundary_guard = true;     ///< apply H_s to samples failing Lemma 5 (false: ablation)
  HsMode hs_mode = HsMode::gap_chord;
  double hs_offset = 0.0;         ///< bisector_line only, fraction of the nearest-neighbour distance
  double max_gap_degrees = 60.0;  ///< Lemma 5: every test neighbour has another within 60° each side
  /// Test set of Lemma 5: 0 = all k neighbours (the paper's "within lfs/2", which for k <= k_{1/2,ε}
  /// holds for all k nearest by Theorem 6); > 0 = neighbours with |q| <= factor · R_unclipped, but at
  /// least min_test_neighbours (pipeline.md's proposal, e.g. 2).
  double test_radius_factor = 0.0;
  std::size_t min_test_neighbours = 6;
  /// is_boundary for samples failing Lemma 5: only when the estimated distance to the sample front
  /// (front_distance) is <= boundary_band * (local spacing: mean nearest-neighbour distance of s and
  /// its k neighbours). +inf = every sample failing Lemma 5 (the literal premise test). Does not
  /// affect φ: H_s is applied on every failure. 0.9 pairs with chord_and_support; with
  /// FrontEstimate::chord the balanced value is 0.8 (the previous default).
  double boundary_band = 0.9;
  FrontEstimate front_estimate = FrontEstimate::chord_and_support;
  /// Second-layer guard (issue 7, sharp creases): the restricted cell does not see a second sheet
  /// lying along s's normal (its bisectors barely clip the tangent plane), so φ keeps its one-sheet
  /// value and the graph's balls join two sheets closer than c·φ. When s's neighbours split by
  /// height into two planar layers (gap >= layer_gap own-layer spacings, every sample of the other
  /// layer >= layer_separation times the largest residual of s's layer off its plane, so noise
  /// does not pass, and the layers within layer_max_angle_degrees of parallel, so a crease of the
  /// surface itself does not either), with d = distance from s to the other layer's plane:
  ///   * d >= layer_drop own-layer spacings: φ <= layer_phi_factor · d (the medial axis lies between
  ///     the layers, lfs <= d/2; 0.36 keeps c·φ <= 0.9 d for the default c = 2.5, so the graph does not
  ///     join the layers);
  ///   * d < layer_drop spacings, layers diverging by more than layer_diverging_degrees (a fold
  ///     closer than the sampling resolves): s is dropped, status degenerate and φ NaN, counted in
  ///     second_layer_dropped;
  ///   * d < layer_drop spacings, parallel layers (a plate thinner than the spacing): unchanged,
  ///     the layers merge into one sheet.
  /// Then the dropped set grows layer_grow_passes times into samples without a second layer of
  /// their own that have >= layer_grow_neighbours dropped kNN neighbours (next to a fold line the
  /// layers are too close to tell apart by height; kept, those samples join the halves again).
  /// 0 passes or neighbours = no growth.
  /// Off by default: on the synthetic 10° and 20° folds it turns a handle into a fold left out
  /// (tests/test_robustness.cpp), but on real scans it also fires where no second sheet is (measured
  /// 2026-12-14 on libcgal-demo's point sets, guard on vs off: building.ply 5012 samples dropped,
  /// components 78 -> 155, loops 85 -> 163; ball.ply 118 dropped, unused 1 -> 8; cube.pwn 57
  /// dropped near its edges; the bunny's ears 22), so it is for inputs known to fold onto themselves.
  bool layer_guard = false;
  double layer_gap = 0.25;
  double layer_separation = 4.0;
  double layer_max_angle_degrees = 30.0;
  double layer_phi_factor = 0.36;
  double layer_drop = 1.0;
  double layer_diverging_degrees = 3.0;
  unsigned layer_grow_passes = 3;
  std::size_t layer_grow_neighbours = 4;
  bool early_exit = true;         ///< security-radius exit (identical cells; off only for testing)
  std::size_t grain = 512;        ///< points per parallel task
};

struct LfsDiagnostics {
  std::size_t points = 0;
  std::size_t ok = 0, cut_by_hs = 0, degenerate = 0;
  std::size_t boundary = 0;          ///< is_boundary set
  std::size_t failed_lemma5 = 0;     ///< largest angular gap above the threshold
  std::size_t unbounded = 0;         ///< cell from the k neighbours still touches the start square
  std::size_t unbounded_after_hs = 0;///< still touching it after H_s (φ then reflects the square)
  std::size_t uncertified = 0;       ///< security-radius exit never fired: k too small to certify
  std::size_t pca_fallback = 0;      ///< closed-form eigen solver replaced by the iterative one
  std::size_t invalid_clips = 0;     ///< rejected half-planes (should stay 0)
  std::size_t second_layer_clamped = 0;  ///< φ lowered to layer_phi_factor · (distance to a second layer)
  std::size_t second_layer_dropped = 0;  ///< degenerate: a diverging second layer too close to resolve, or grown from those
  std::size_t neighbours_processed = 0;  ///< total over points (mean = this / points)
};

struct LfsResult {
  std::vector<double> phi;            ///< n; NaN for degenerate samples
  std::vector<float> normals;         ///< 3n, unit normal of the PCA plane (unoriented; 0 if degenerate)
  /// n; 1 = cell unbounded by the neighbours, or Lemma 5 failed with the sample front within
  /// boundary_band local spacings (see LfsOptions::boundary_band)
  std::vector<std::uint8_t> is_boundary;
  std::vector<CellStatus> status;     ///< n
  /// n; estimated distance from s to the local sample front (LfsOptions::front_estimate; 0 when s
  /// lies on it, i.e. a gap >= 180°), +inf when Lemma 5 holds, NaN if degenerate.
  std::vector<double> front_distance;
  LfsDiagnostics diagnostics;
};

/// Throws Error(invalid_argument) when knn.size() != points.size(), options.k > knn.k, the
/// effective k exceeds kMaxCellNeighbours (96) or is < 2, max_gap_degrees is not in (0, 360), or a
/// layer_* option is negative (or an angle not in [0, 90)).
LfsResult estimate_lfs(const PointView& points, const KnnResult& knn, const LfsOptions& options = {});

namespace detail {

/// estimate_lfs's PCA step, declared here for the tests (not part of the stable API).
struct SmallestEigenpair {
  double eigenvalues[3];  ///< ascending
  double vector[3];       ///< unit eigenvector of eigenvalues[0]
  bool iterative;         ///< solved by Eigen's iterative SelfAdjointEigenSolver (see below)
};

/// Eigenvalues of the symmetric matrix [[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]] and a
/// unit eigenvector of the smallest, in closed form: the trigonometric solution of the
/// characteristic cubic of the shifted and scaled matrix, then the eigenvector as the best
/// conditioned cross product of two rows of A - λ0 I. When λ0 is (nearly) repeated, so that no
/// cross product is well conditioned, or the entries are not finite, the result is that of Eigen's
/// iterative SelfAdjointEigenSolver instead (iterative = true).
/// Accuracy where it is not iterative: angle to the exact eigenvector about u / g^2 (u = 2^-53,
/// g = (λ1 - λ0) / max |λ|: near a double root the cubic's root is only accurate to about u / g);
/// the smallest eigenvalue to about u max |λ| / g, the other two to about sqrt(u) max |λ| where
/// they (nearly) coincide.
SmallestEigenpair smallest_eigenpair(double a00, double a01, double a02, double a11, double a12,
                                     double a22) noexcept;

}  // namespace detail

}  // namespace lfsrecon
