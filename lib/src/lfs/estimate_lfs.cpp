// estimate_lfs: φ(s) ≈ ε·lfs(s) by Scheffer & Vahrenhold's Algorithm 2 with the boundary guard H_s
// (contract in lfsrecon/lfs/estimate_lfs.hpp; design in pipeline.md §2.1).
// Complexity: O(n k); per point a PCA (closed-form 3x3 eigen solve), k projections, ~10 exact clips.
// Thread safety: reentrant; one parallel_reduce over point blocks (per-block scratch; the diagnostic
// counts are exact integer sums, so their join order does not matter),
// every point written independently, so the output is bit-identical for any thread count.
//
// Design of H_s (the paper leaves its construction open; pipeline.md proposed one line through s
// perpendicular to the bisector of the largest gap). We clip instead, for EVERY angular gap wider
// than the Lemma-5 threshold between consecutive neighbour directions g1 -> g2 (CCW):
//   * gap < 180°: by the chord line through g1 and g2 (s is strictly on its inner side);
//   * gap >= 180° (s is an extreme sample, outside its neighbours' hull): by the two lines through
//     s along g1 and g2, keeping the wedge that contains the sample directions.
// Why: the part of Vor(s) ∩ T̃_s that no sample constrains is the part inside the empty wedge beyond
// the samples bounding it. The triangle s g1 g2 is spanned by three samples of Γ and, for a boundary
// that is smooth at the sampling scale, lies in Γ (up to curvature terms), so it may stay; what lies
// beyond the chord is exactly where ∂Γ can cross the cell and where cut-off Voronoi vertices
// (Fig. 2) live. Compared with a line through s, the chord keeps the genuine part of the cell of
// samples one or two rows inside the boundary (their gap-bounding neighbours are boundary samples,
// so the chord runs along the sample front and rarely cuts their bounded cells), and it follows the
// sample front instead of an estimated bisector. For a sample on the front the chord passes
// (nearly) through s, which is what the line-through-s construction does there. A cut at the
// chord removes at most the region no sample certifies, so φ near the boundary tracks the local
// spacing instead of the start square.
//
// Lemma 5's test set: all k neighbours (the paper's "within lfs/2": by Theorem 6 the k <= k_{1/2,ε}
// nearest neighbours all are). A smaller set can only widen gaps: with pipeline.md's 2·R_unclipped
// (about the first ring) blue-noise interior samples with 5 Delaunay neighbours (gaps of 72°) fail,
// while with all 16 about 1-2% of interior samples still show a gap just above 60°; their chords lie
// beyond the cell, so H_s leaves them unchanged.
//
// The boundary flag: failing Lemma 5 marks samples up to about two spacings from the boundary
// (the empty region beyond the sample front is seen from that far), far wider than "near the
// boundary". A sample is therefore flagged when its cell is unbounded, or when it fails Lemma 5 and
// the estimated distance to the sample front is within boundary_band times the local spacing (mean
// nearest-neighbour distance of s and its neighbours). The default estimate averages the distance to
// the nearest failing chord with the support distance across it (blended_front): against the sample
// truth (distance to ∂Γ < spacing) it met precision and recall >= 0.95 on 19 of 20 shape/seed pairs
// (chord alone, band 0.8: 9 of 20); the rest is the random empty band beyond the sample front.
//
// Second layer (issue 7; LfsOptions::layer_guard). A second sheet closer than c·φ - a fold of 10°,
// a plate - lies almost along s's normal: the bisector of s and a sample q straight above it is
// nearly parallel to the tangent plane and clips Vor(s) ∩ T̃_s barely or not at all, so φ keeps its
// one-sheet value and the graph joins the sheets; on the 10° fold that made a handle where the
// joined zone ended. The 3D Voronoi cell does see the other sheet (its extent along the normal is
// about half the layer distance d, and lfs <= d/2). We test for it from the neighbours' heights
// over the PCA plane: split at the widest height gap, fit a plane to s's side, and accept a second
// layer only when every sample of the other side lies clearly off that plane (layer_separation
// times the largest residual, and layer_gap own-layer spacings: Gaussian noise of 0.2 spacings
// passes neither, since its heights are not two planar clusters) and the two planes are within
// layer_max_angle_degrees of parallel (a 90° crease is two planes too, but not layers). Then:
// d large enough to separate (>= layer_drop spacings) -> φ <= layer_phi_factor·d, so c·φ < d and
// the layers stay apart in the graph; closer and diverging (a fold the sampling cannot resolve) ->
// s is dropped as degenerate, i.e. left out with more boundary and counted, rather than joined
// into a handle; closer and parallel (a plate thinner than the spacing) -> unchanged, the layers
// merge into one sheet as before. The prefilter (range of heights below layer_gap nearest-
// neighbour distances) ends the test after one pass over k heights on smooth surfaces.
// Within ~0.35 spacings of each other (next to the fold line) the layers cannot be told
// apart by height; those samples keep their φ and their balls would bridge the dropped zone (a
// dropped sample still gets edges from its neighbours' balls, reconstruct.cpp's rule for φ = 0),
// joining the halves again. So the dropped set is grown afterwards, layer_grow_passes times, into
// samples with no second layer of their own that have >= layer_grow_neighbours dropped kNN
// neighbours; samples that found a second layer (bounded φ) stop the growth, so it stays in the
// fold zone. Costs nothing when nothing was dropped.
#include "lfsrecon/lfs/estimate_lfs.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/parallel_reduce.h>

#include "../core/in_range.hpp"
#include "../core/working_scale.hpp"
#include "lfsrecon/core/error.hpp"
#include "lfsrecon/lfs/restricted_voronoi_cell.hpp"

namespace lfsrecon {

// Why a closed form of our own: Eigen's iterative SelfAdjointEigenSolver costs several times more,
// and its computeDirect builds all three eigenvectors while run() needs only the normal. From the
// math:
//  * B = (A - q I) / p with q = tr A / 3 and p = sqrt(tr (A - q I)^2 / 6) has tr B = 0 and
//    tr B^2 = 6, so its characteristic polynomial is β^3 - 3 β - det B and its eigenvalues are
//    β_j = 2 cos(θ + 2πj/3), θ = acos(det B / 2) / 3 in [0, π/3] (j = 1 the smallest, j = 0 the
//    largest), all in [-2, 2]. Shifting first keeps the eigenvalue differences at full precision
//    relative to p; scaling keeps every product O(1).
//  * With β0 the smallest, M = B - β0 I is positive semidefinite of rank 2, and its adjugate is
//    (β1 - β0)(β2 - β0) v vᵀ: column c of adj M (the cross product of rows c+1 and c+2 of M) has
//    length proportional to |v_c|, so the column with the largest diagonal entry (a 2x2 cofactor) is
//    the best conditioned cross product, chosen without forming the other two.
//  * That cofactor is >= (β1 - β0)(β2 - β0) / 3 >= β1 - β0 (β2 - β0 >= 3 when tr B = 0, tr B^2 = 6).
//    β0 carries an error of about u (1 + |q| / p) / (β1 - β0) (the rounding of A - q I, amplified
//    by the cubic near a double root), which tilts v by that over β1 - β0 again: requiring
//    cofactor^2 > 1e-8 (1 + |q| / p) keeps the tilt near 1e-8. Below it λ0 is (nearly) repeated and
//    v is not determined by M's rows in floating point; the iterative solver decides.
detail::SmallestEigenpair detail::smallest_eigenpair(double a00, double a01, double a02, double a11, double a12,
                                                     double a22) noexcept {
  const double q = (a00 + a11 + a22) / 3.0;
  const double d0 = a00 - q, d1 = a11 - q, d2 = a22 - q;
  const double p2 = (d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6.0;
  if (p2 > 0 && p2 <= std::numeric_limits<double>::max()) {  // false for NaN, inf and A = q I
    const double p = std::sqrt(p2), ip = 1.0 / p;
    const double b00 = d0 * ip, b11 = d1 * ip, b22 = d2 * ip, b01 = a01 * ip, b02 = a02 * ip, b12 = a12 * ip;
    const double det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02);
    constexpr double kTwoPi = 6.28318530717958647692;
    const double beta0 = 2.0 * std::cos((std::acos(std::clamp(0.5 * det, -1.0, 1.0)) + kTwoPi) / 3.0);
    // The other two roots of β^3 - 3 β - det B = (β - β0)(β^2 + β0 β + β0^2 - 3): one square root
    // instead of a second trigonometric function.
    const double r = std::sqrt(std::max(0.0, 3.0 * (2.0 - beta0) * (2.0 + beta0)));
    const double beta1 = -0.5 * (beta0 + r), beta2 = 0.5 * (r - beta0);
    const double m00 = b00 - beta0, m11 = b11 - beta0, m22 = b22 - beta0;
    const double c0 = m11 * m22 - b12 * b12, c1 = m00 * m22 - b02 * b02, c2 = m00 * m11 - b01 * b01;
    const double x01 = b02 * b12 - b01 * m22, x02 = b01 * b12 - b02 * m11, x12 = b01 * b02 - b12 * m00;
    // Column choice by index arithmetic, not branches: which cofactor is largest follows the
    // normal's largest axis, a coin flip over the samples of a curved surface.
    const double adj[3][3] = {{c0, x01, x02}, {x01, c1, x12}, {x02, x12, c2}};
    int col = c1 > c0;
    col = c2 > adj[col][col] ? 2 : col;
    const double* v = adj[col];
    if (v[col] * v[col] > 1e-8 * (1.0 + std::fabs(q) * ip)) {
      // Divided, not multiplied by the reciprocal: an axis-aligned normal comes out exactly
      // (0, 0, 1) (sqrt(fl(c^2)) = |c|), so exactly planar input keeps exact projections.
      const double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
      return {{q + p * beta0, q + p * beta1, q + p * beta2}, {v[0] / len, v[1] / len, v[2] / len}, false};
    }
  }
  Eigen::Matrix3d a;
  a << a00, a01, a02, a01, a11, a12, a02, a12, a22;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(a);
  const Eigen::Vector3d ev = es.eigenvalues(), v = es.eigenvectors().col(0);
  return {{ev(0), ev(1), ev(2)}, {v(0), v(1), v(2)}, true};
}

namespace {

using detail::HalfPlane;

constexpr double kPi = 3.14159265358979323846;
/// Pseudo-angle sectors of the fast Lemma-5 test (12 per quadrant, at most 7.6° wide).
constexpr int kSectors = 48;
constexpr int kMinLayer = 3;

// Per-point diagnostic bits, reduced after the parallel loop.
enum : std::uint8_t {
  kFailedLemma5 = 1,
  kUnbounded = 2,
  kUnboundedAfterHs = 4,
  kUncertified = 8,
  kPcaFallback = 16,
  kInvalidClip = 32,
  kLayerClamped = 64,
  kLayerDropped = 128,
};

struct Params {
  std::size_t k;
  bool guard;
  HsMode mode;
  double hs_offset;
  double cos_threshold;   // cos(max gap) minus a tolerance of 1e-9 against rounding at exact ties
  bool reflex_threshold;  // threshold >= 180°: only cross-product test applies
  double test_factor2;
  std::size_t min_test;
  bool early_exit;
  double band;
  FrontEstimate front_mode;
  bool layer_guard;
  double layer_gap;
  double layer_phi;
  double layer_drop;
  double layer_sep;
  double layer_max_slope2;
  double layer_div_slope2;
  // Fast test: reach_i = largest d with extent(sectors i..i+d) < threshold; reach_class[r] = the
  // sectors with reach r < kSectors (reach kSectors never fails), max_reach the largest such r.
  std::uint64_t reach_class[kSectors];
  int max_reach;
};

// Polar angle in degrees of pseudo-angle pa (continuous, pa in [0, 8)): the diamond map sends
// quadrant q, fraction f to 90 q + atan(f / (1 - f)).
double pseudo_to_degrees(double pa) {
  const double q = std::floor(pa), f = pa - q;
  return 90.0 * q + std::atan2(f, 1.0 - f) * 180.0 / kPi;
}

// Pseudo-angle in [0, 4): monotone in the polar angle, no trigonometry (sorting only).
// Branch-free where SSE2 is available: the sign of y is a coin flip over a sample's neighbours, and
// the branch GCC 12 makes of the select (and of an arithmetic +-1 spelling of it) was mispredicted
// about once per two neighbours. Same bits: 1 + (-r) == 1 - r exactly, and a NaN y takes the
// 3 + r side as in the select.
inline double pseudo_angle(double x, double y) noexcept {
  const double r = x / (std::fabs(x) + std::fabs(y));
#if defined(__SSE2__)
  const __m128d ge = _mm_cmpge_sd(_mm_set_sd(y), _mm_setzero_pd());
  const __m128d off = _mm_or_pd(_mm_and_pd(ge, _mm_set_sd(1.0)), _mm_andnot_pd(ge, _mm_set_sd(3.0)));
  return _mm_cvtsd_f64(_mm_add_sd(off, _mm_xor_pd(_mm_set_sd(r), _mm_and_pd(ge, _mm_set_sd(-0.0)))));
#else
  return y >= 0 ? 1.0 - r : 3.0 + r;
#endif
}

struct PointResult {
  double phi;
  float normal[3];
  std::uint8_t boundary;
  CellStatus status;
  std::uint8_t bits;
  std::uint8_t processed;
  double front;
  std::uint8_t layer;  // second layer: 0 none, 1 dropped, 2 found (φ bounded or left)
};

void count(const PointResult& r, LfsDiagnostics& dg) noexcept {
  dg.ok += r.status == CellStatus::ok;
  dg.cut_by_hs += r.status == CellStatus::cut_by_hs;
  dg.degenerate += r.status == CellStatus::degenerate;
  dg.boundary += r.boundary;
  dg.failed_lemma5 += (r.bits & kFailedLemma5) != 0;
  dg.unbounded += (r.bits & kUnbounded) != 0;
  dg.unbounded_after_hs += (r.bits & kUnboundedAfterHs) != 0;
  dg.uncertified += (r.bits & kUncertified) != 0 && r.status != CellStatus::degenerate;
  dg.pca_fallback += (r.bits & kPcaFallback) != 0;
  dg.invalid_clips += (r.bits & kInvalidClip) != 0;
  dg.second_layer_clamped += (r.bits & kLayerClamped) != 0;
  dg.second_layer_dropped += (r.bits & kLayerDropped) != 0;
  dg.neighbours_processed += r.processed;
}

void merge(const LfsDiagnostics& from, LfsDiagnostics& into) noexcept {
  into.ok += from.ok;
  into.cut_by_hs += from.cut_by_hs;
  into.degenerate += from.degenerate;
  into.boundary += from.boundary;
  into.failed_lemma5 += from.failed_lemma5;
  into.unbounded += from.unbounded;
  into.unbounded_after_hs += from.unbounded_after_hs;
  into.uncertified += from.uncertified;
  into.pca_fallback += from.pca_fallback;
  into.invalid_clips += from.invalid_clips;
  into.second_layer_clamped += from.second_layer_clamped;
  into.second_layer_dropped += from.second_layer_dropped;
  into.neighbours_processed += from.neighbours_processed;
}

class PointWorker {
 public:
  PointWorker(const PointView& points, const KnnResult& knn, const Params& p)
      : knn_(knn), p_(p), base_(static_cast<const unsigned char*>(points.data())),
        stride_(points.stride_bytes()), f64_(points.scalar_type() == ScalarType::f64) {}

  /// Hides the latency of the scattered neighbour reads of a later point.
  void prefetch(std::size_t i) const noexcept {
    const index_t* nb = knn_.indices.data() + i * knn_.k;
    for (std::size_t j = 0; j < p_.k; ++j)
      if (nb[j] != invalid_index) __builtin_prefetch(base_ + static_cast<std::size_t>(nb[j]) * stride_);
  }

  PointResult run(std::size_t i) noexcept {
    PointResult r{std::numeric_limits<double>::quiet_NaN(), {0, 0, 0}, 0, CellStatus::degenerate, 0, 0,
                  std::numeric_limits<double>::quiet_NaN(), 0};
    double sp[3];
    load(i, sp);
    const double sx = sp[0], sy = sp[1], sz = sp[2];
    const index_t* nb = knn_.indices.data() + i * knn_.k;
    int m = 0, distinct = 0;
    for (std::size_t j = 0; j < p_.k; ++j) {
      const index_t idx = nb[j];
      if (idx == invalid_index) break;
      // Offsets relative to s, squared length exactly as the kNN contract computes it: the
      // cell depends only on differences, which makes it translation- and scale-covariant.
      double pq[3];
      load(idx, pq);
      const double dx = pq[0] - sx, dy = pq[1] - sy, dz = pq[2] - sz;
      q_[m][0] = dx;
      q_[m][1] = dy;
      q_[m][2] = dz;
      d2_[m] = dx * dx + dy * dy + dz * dz;
      distinct += d2_[m] > 0;
      ++m;
    }
    m_ = m;
    if (distinct < 3) return r;

    // PCA about the centroid of s and its neighbours (in offsets, so no cancellation at large
    // translations). The closed form is accurate for the eigenvector of the most distinct
    // eigenvalue; when the two smallest nearly coincide the normal is not the distinct one.
    // Scalar accumulation of the 6 distinct entries (Eigen's outer-product temporaries cost a
    // store-forwarding stall per neighbour).
    double cx = 0, cy = 0, cz = 0;
    for (int j = 0; j < m; ++j) {
      cx += q_[j][0];
      cy += q_[j][1];
      cz += q_[j][2];
    }
    const double inv = 1.0 / static_cast<double>(m + 1);
    cx *= inv;
    cy *= inv;
    cz *= inv;
    // s itself sits at the origin: its centred offset is -c.
    double xx = cx * cx, xy = cx * cy, xz = cx * cz, yy = cy * cy, yz = cy * cz, zz = cz * cz;
    for (int j = 0; j < m; ++j) {
      const double dx = q_[j][0] - cx, dy = q_[j][1] - cy, dz = q_[j][2] - cz;
      xx += dx * dx;
      xy += dx * dy;
      xz += dx * dz;
      yy += dy * dy;
      yz += dy * dz;
      zz += dz * dz;
    }
    const detail::SmallestEigenpair pca = detail::smallest_eigenpair(xx, xy, xz, yy, yz, zz);
    Eigen::Vector3d ev(pca.eigenvalues[0], pca.eigenvalues[1], pca.eigenvalues[2]);
    Eigen::Vector3d n(pca.vector[0], pca.vector[1], pca.vector[2]);  // unit either way
    if (pca.iterative) {
      r.bits |= kPcaFallback;
    } else if (!(ev(1) - ev(0) >= 1e-3 * ev(2))) {
      Eigen::Matrix3d cov;
      cov << xx, xy, xz, xy, yy, yz, xz, yz, zz;
      solver_.compute(cov);
      ev = solver_.eigenvalues();
      n = solver_.eigenvectors().col(0);
      r.bits |= kPcaFallback;
    }
    if (!(ev(2) > 0) || !(ev(1) > 1e-12 * ev(2))) return r;  // collinear neighbourhood
    int big = 0;
    for (int d = 1; d < 3; ++d)
      if (std::fabs(n(d)) > std::fabs(n(big))) big = d;
    if (n(big) < 0) n = -n;  // canonical sign: reproducible bases
    // Orthonormal tangent basis built from n (orthonormal to ~1e-16, which the security-radius
    // exit relies on: projections never lengthen a vector by more than 1e-13).
    int small = 0;
    for (int d = 1; d < 3; ++d)
      if (std::fabs(n(d)) < std::fabs(n(small))) small = d;
    const Eigen::Vector3d e = Eigen::Vector3d::Unit(small);
    const Eigen::Vector3d u = n.cross(e).normalized();
    const Eigen::Vector3d v = n.cross(u);
    for (int d = 0; d < 3; ++d) r.normal[d] = static_cast<float>(n(d));

    for (int j = 0; j < m; ++j) {
      planes_[j].ax = q_[j][0] * u(0) + q_[j][1] * u(1) + q_[j][2] * u(2);
      planes_[j].ay = q_[j][0] * v(0) + q_[j][1] * v(1) + q_[j][2] * v(2);
      planes_[j].b = 0.5 * d2_[j];
    }
    if (p_.layer_guard)  // heights above the plane: read by second_layer() only
      for (int j = 0; j < m; ++j) z_[j] = q_[j][0] * n(0) + q_[j][1] * n(1) + q_[j][2] * n(2);
    double layer = p_.layer_guard ? second_layer() : std::numeric_limits<double>::infinity();
    if (layer < std::numeric_limits<double>::infinity()) r.layer = 2;
    if (layer < std::numeric_limits<double>::infinity() && layer < p_.layer_drop * layer_spacing_) {
      if (layer_diverging_) {
        r.bits |= kLayerDropped;
        r.layer = 1;
        r.status = CellStatus::degenerate;
        return r;
      }
      layer = std::numeric_limits<double>::infinity();  // parallel and unresolvable: one sheet
    }

    const double box = 4.0 * std::sqrt(d2_[m - 1]);
    cell_.reset(box);
    const CellClipStats st = clip_by_neighbours(cell_, std::span<const HalfPlane>(planes_, static_cast<std::size_t>(m)),
                                                p_.early_exit);
    r.processed = static_cast<std::uint8_t>(std::min(st.processed, 255));
    if (!st.certified) r.bits |= kUncertified;
    if (st.invalid) r.bits |= kInvalidClip;
    const bool unbounded = cell_.touches_box();
    if (unbounded) r.bits |= kUnbounded;

    // Lemma 5's premise on the test set, by consecutive directions in angular order.
    int nt = 0;
    const double limit2 = p_.test_factor2 > 0 ? p_.test_factor2 * cell_.max_radius2() : 0;
    for (int j = 0; j < m; ++j) {
      const bool in_set = p_.test_factor2 <= 0 || static_cast<std::size_t>(j) < p_.min_test || d2_[j] <= limit2;
      if (!in_set) break;  // sorted by distance: the rest is farther
      if (planes_[j].ax == 0 && planes_[j].ay == 0) continue;  // straight above s: no direction
      order_[nt] = j;
      angle_[j] = pseudo_angle(planes_[j].ax, planes_[j].ay);
      ++nt;
    }
    if (nt >= 2 && sectors_pass(nt)) {
      r.front = std::numeric_limits<double>::infinity();
      r.boundary = static_cast<std::uint8_t>(unbounded);
      if (unbounded) r.bits |= kUnboundedAfterHs;
      r.phi = std::sqrt(cell_.max_radius2());
      r.status = CellStatus::ok;
      bound_by_layer(layer, r);
      return r;
    }
    for (int a = 1; a < nt; ++a) {  // insertion sort by pseudo-angle, index as tie-break
      const int x = order_[a];
      int b = a - 1;
      while (b >= 0 && (angle_[order_[b]] > angle_[x] || (angle_[order_[b]] == angle_[x] && order_[b] > x))) {
        order_[b + 1] = order_[b];
        --b;
      }
      order_[b + 1] = x;
    }
    int gaps = 0;  // failing gaps, as (first, second) positions in order_
    if (nt < 2) {  // one direction: the gap is the full turn
      gap_from_[0] = gap_to_[0] = nt == 1 ? order_[0] : 0;
      gap_reflex_[0] = true;
      gaps = nt;
    } else {
      for (int a = 0; a < nt; ++a) {
        const int g = order_[a], h = order_[(a + 1) % nt];
        bool reflex = false;
        if (gap_too_wide(g, h, a == nt - 1, reflex)) {
          gap_from_[gaps] = g;
          gap_to_[gaps] = h;
          gap_reflex_[gaps] = reflex;
          ++gaps;
        }
      }
    }
    const bool failed = gaps > 0 || nt == 0;
    if (failed) r.bits |= kFailedLemma5;
    // Distance from s to the sample front: the nearest chord of a failing gap (0 when a gap is
    // reflex, i.e. s itself is on the front).
    double front = failed ? (gaps > 0 ? std::numeric_limits<double>::infinity() : 0.0)
                          : std::numeric_limits<double>::infinity();
    int nearest = -1;
    for (int t = 0; t < gaps; ++t) {
      const double cd = chord_distance(t);
      if (cd < front) {
        front = cd;
        nearest = t;
      }
    }
    if (p_.front_mode == FrontEstimate::chord_and_support && nearest >= 0 && front > 0) front = blended_front(nearest, front);
    r.front = front;
    r.boundary = static_cast<std::uint8_t>(unbounded || (failed && front <= p_.band * local_spacing(i)));

    bool cut = false;
    if (p_.guard && failed && gaps > 0) {
      if (p_.mode == HsMode::gap_chord) {
        for (int t = 0; t < gaps; ++t) cut |= apply_chord(t, r);
      } else {
        cut |= apply_bisector(gaps, r);
      }
      if (cell_.touches_box()) r.bits |= kUnboundedAfterHs;
    } else if (unbounded) {
      r.bits |= kUnboundedAfterHs;
    }
    r.phi = std::sqrt(cell_.max_radius2());
    r.status = cut ? CellStatus::cut_by_hs : CellStatus::ok;
    bound_by_layer(layer, r);
    return r;
  }

 private:
  void bound_by_layer(double layer, PointResult& r) const noexcept {
    if (layer * p_.layer_phi < r.phi) {
      r.phi = layer * p_.layer_phi;
      r.bits |= kLayerClamped;
    }
  }

  // Least-squares plane w = c0 + c1 x + c2 y through the cnt points (x, y, w); false when the
  // points are (nearly) collinear in (x, y).
  static bool fit_plane(const double* x, const double* y, const double* w, int cnt, double c[3]) noexcept {
    double sx = 0, sy = 0, sw = 0;
    for (int a = 0; a < cnt; ++a) {
      sx += x[a];
      sy += y[a];
      sw += w[a];
    }
    const double inv = 1.0 / cnt;
    const double mx = sx * inv, my = sy * inv, mw = sw * inv;
    double xx = 0, xy = 0, yy = 0, xw = 0, yw = 0;
    for (int a = 0; a < cnt; ++a) {
      const double dx = x[a] - mx, dy = y[a] - my, dw = w[a] - mw;
      xx += dx * dx;
      xy += dx * dy;
      yy += dy * dy;
      xw += dx * dw;
      yw += dy * dw;
    }
    const double det = xx * yy - xy * xy;
    if (!(det > 1e-9 * (xx + yy) * (xx + yy))) return false;
    c[1] = (xw * yy - yw * xy) / det;
    c[2] = (yw * xx - xw * xy) / det;
    c[0] = mw - c[1] * mx - c[2] * my;
    return true;
  }

  // Second-layer test (see the file comment): the distance along the normal from s to a second
  // layer of samples in its neighbourhood, +inf if there is none. Sets layer_spacing_ (nearest
  // neighbour on s's own layer) and layer_diverging_ (the layers are not parallel).
  double second_layer() noexcept {
    constexpr double inf = std::numeric_limits<double>::infinity();
    const int m = m_;
    double zmin = 0, zmax = 0;
    for (int j = 0; j < m; ++j) {
      zmin = std::min(zmin, z_[j]);
      zmax = std::max(zmax, z_[j]);
    }
    // Cheap exit for (almost) every sample of a smooth surface: the heights cannot hold a gap of
    // layer_gap own-layer spacings (>= the nearest-neighbour distance).
    const double nn2 = nearest_d2();
    if ((zmax - zmin) * (zmax - zmin) < p_.layer_gap * p_.layer_gap * nn2) return inf;
    // s and its neighbours sorted by height (s = slot m, height 0); split at the widest height gap
    // that leaves kMinLayer samples on either side.
    z_[m] = 0.0;
    planes_[m].ax = 0;
    planes_[m].ay = 0;
    int cnt = 0;
    for (int j = 0; j <= m; ++j) {
      int b = cnt - 1;
      while (b >= 0 && z_[zorder_[b]] > z_[j]) {
        zorder_[b + 1] = zorder_[b];
        --b;
      }
      zorder_[b + 1] = j;
      ++cnt;
    }
    double best = -1;
    int at = -1;
    for (int a = kMinLayer - 1; a + kMinLayer < cnt; ++a) {
      const double g = z_[zorder_[a + 1]] - z_[zorder_[a]];
      if (g > best) {
        best = g;
        at = a;
      }
    }
    if (at < 0) return inf;
    const bool s_low = z_[zorder_[at]] >= 0.0;
    const int lo = s_low ? 0 : at + 1, hi = s_low ? at + 1 : cnt;
    const int olo = s_low ? at + 1 : 0, ohi = s_low ? cnt : at + 1;
    if (hi - lo < kMinLayer + 1) return inf;
    double sp2 = inf;
    int ns = 0;
    for (int a = lo; a < hi; ++a) {
      const int j = zorder_[a];
      if (j < m && d2_[j] > 0) sp2 = std::min(sp2, d2_[j]);
      fx_[ns] = planes_[j].ax;
      fy_[ns] = planes_[j].ay;
      fw_[ns] = z_[j];
      ++ns;
    }
    if (!(sp2 < inf)) return inf;
    // s's layer: a plane through its side; the other side measured from that plane.
    double cs[3];
    if (!fit_plane(fx_, fy_, fw_, ns, cs)) return inf;
    double res = 0;
    for (int a = 0; a < ns; ++a) res = std::max(res, std::fabs(fw_[a] - cs[0] - cs[1] * fx_[a] - cs[2] * fy_[a]));
    int no = 0;
    double wmin = inf;
    for (int a = olo; a < ohi; ++a) {
      const int j = zorder_[a];
      fx_[no] = planes_[j].ax;
      fy_[no] = planes_[j].ay;
      fw_[no] = z_[j] - cs[0] - cs[1] * fx_[no] - cs[2] * fy_[no];
      wmin = std::min(wmin, std::fabs(fw_[no]));
      ++no;
    }
    // Separated layers: every sample of the other side lies farther from s's plane than the
    // largest residual of s's side by a wide margin, and at least layer_gap spacings.
    if (wmin < p_.layer_sep * res || wmin * wmin < p_.layer_gap * p_.layer_gap * sp2) return inf;
    // The other layer as a plane over s's tangent plane: its height at s is the layer distance,
    // its slope the angle between the layers.
    double co[3];
    if (!fit_plane(fx_, fy_, fw_, no, co)) return inf;
    const double slope2 = co[1] * co[1] + co[2] * co[2];
    if (slope2 > p_.layer_max_slope2) return inf;  // a crease, not a second layer
    layer_spacing_ = std::sqrt(sp2);
    layer_diverging_ = slope2 > p_.layer_div_slope2;
    return std::fabs(co[0] - cs[0]);
  }

  // Fast sufficient test for Lemma 5 without sorting: mark the pseudo-angle sectors hit by the test
  // directions; if from every hit sector the next hit sector lies within reach (the angular extent
  // from the start of the one to the end of the other is below the threshold), no gap between
  // consecutive directions can exceed it. Failing this, the exact sorted test decides.
  bool sectors_pass(int nt) const noexcept {
    std::uint64_t mask = 0;
    for (int a = 0; a < nt; ++a) {
      const int b = std::min(kSectors - 1, static_cast<int>(angle_[order_[a]] * (kSectors / 4)));
      mask |= std::uint64_t{1} << b;
    }
    // Hit sector i fails iff sectors i+1 .. i+reach_i (cyclic) are all empty. For every sector at
    // once: after step s, bit i of `run` says sectors i+1 .. i+s are empty, and the sectors of reach
    // s are checked then. A fixed number of steps (the largest reach) instead of a loop over the
    // hit sectors whose exit was mispredicted once per sample.
    const std::uint64_t all = (std::uint64_t{1} << kSectors) - 1;
    const std::uint64_t empty = ~mask & all;
    std::uint64_t run = all;
    std::uint64_t fail = p_.reach_class[0];
    for (int s = 1; s <= p_.max_reach; ++s) {
      run &= ((empty >> s) | (empty << (kSectors - s))) & all;
      fail |= run & p_.reach_class[s];
    }
    return (fail & mask) == 0;
  }

  // Does the angle from direction g to the next direction h (CCW) exceed the threshold? Sets
  // `reflex` when it is >= 180°. The diamond pseudo-angle maps opposite directions exactly 2
  // apart, so the reflex decision comes from the sorted pseudo-angles themselves: a cross-product
  // sign would contradict the sort for (nearly) identical directions, e.g. two lattice neighbours
  // on one ray, whose cross product rounds to either sign.
  bool gap_too_wide(int g, int h, bool wrap, bool& reflex) const noexcept {
    const double dpa = angle_[h] - angle_[g] + (wrap ? 4.0 : 0.0);
    reflex = dpa >= 2.0;
    if (reflex) return true;
    if (p_.reflex_threshold) return false;  // threshold >= 180°: only reflex gaps fail
    const HalfPlane& a = planes_[g];
    const HalfPlane& b = planes_[h];
    // Angle in [0°, 180°), where the cosine is monotone: angle > θ <=> dot < cos θ |a||b|,
    // compared in squares to avoid the square root (signs decide first).
    const double dot = a.ax * b.ax + a.ay * b.ay;
    const double c = p_.cos_threshold;
    const double l2 = (a.ax * a.ax + a.ay * a.ay) * (b.ax * b.ax + b.ay * b.ay);
    if (c >= 0) return dot < 0 || dot * dot < c * c * l2;
    return dot < 0 && dot * dot > c * c * l2;
  }

  // Mean of the chord distance and the support distance: how far s lies behind the outermost
  // neighbour in the direction away from s across the nearest failing chord. The true boundary lies
  // beyond the sample front by a random margin (up to about a Poisson radius); the support line
  // rests on the outermost of several front samples, so its margin is smaller and less variable
  // than that of the two chord samples, but it overshoots when the front is curved or ragged.
  // Averaging the two measured best against the sample truth (figures in the header comment and
  // in test_lfs.cpp's BoundaryFlag test).
  double blended_front(int t, double chord) const noexcept {
    const int g = gap_from_[t], h = gap_to_[t];
    const double ax = planes_[h].ay - planes_[g].ay, ay = planes_[g].ax - planes_[h].ax;
    const double len = std::hypot(ax, ay);
    double support = chord;
    for (int j = 0; j < m_; ++j) support = std::max(support, (ax * planes_[j].ax + ay * planes_[j].ay) / len);
    return 0.5 * (chord + support);
  }

  double chord_distance(int t) const noexcept {
    const int g = gap_from_[t], h = gap_to_[t];
    const double g1x = planes_[g].ax, g1y = planes_[g].ay, g2x = planes_[h].ax, g2y = planes_[h].ay;
    const double c = g1x * g2y - g1y * g2x;
    if (gap_reflex_[t] || !(c > 0)) return 0.0;
    return c / std::hypot(g2x - g1x, g2y - g1y);
  }

  bool clip_hs(const HalfPlane& h, PointResult& r) noexcept {
    const ClipOutcome o = cell_.clip(h);
    if (o == ClipOutcome::invalid) r.bits |= kInvalidClip;
    return o == ClipOutcome::clipped;
  }

  bool apply_chord(int t, PointResult& r) noexcept {
    const int g = gap_from_[t], h = gap_to_[t];
    const double g1x = planes_[g].ax, g1y = planes_[g].ay, g2x = planes_[h].ax, g2y = planes_[h].ay;
    const double c = g1x * g2y - g1y * g2x;
    if (g == h || (gap_reflex_[t] && g1x * g2x + g1y * g2y > 0 && std::fabs(c) <= 1e-12 * (g1x * g1x + g1y * g1y + g2x * g2x + g2y * g2y))) {
      // The gap is (nearly) the full turn: one sample direction. Keep the half-plane towards it.
      return clip_hs(HalfPlane{-g1x, -g1y, 0.0}, r);
    }
    if (!gap_reflex_[t] && c > 0) {
      // Chord through g1, g2: a = perp(g2 - g1) pointing away from s, b = a . g1 = cross(g1, g2).
      return clip_hs(HalfPlane{g2y - g1y, g1x - g2x, c}, r);
    }
    // Reflex (or straight) gap: keep the wedge of sample directions between g2 and g1 (CCW).
    bool cut = clip_hs(HalfPlane{-g1y, g1x, 0.0}, r);
    cut |= clip_hs(HalfPlane{g2y, -g2x, 0.0}, r);
    return cut;
  }

  bool apply_bisector(int gaps, PointResult& r) noexcept {
    double best = -1, dir = 0;
    for (int t = 0; t < gaps; ++t) {
      const HalfPlane& a = planes_[gap_from_[t]];
      const HalfPlane& b = planes_[gap_to_[t]];
      const double t1 = std::atan2(a.ay, a.ax);
      double t2 = std::atan2(b.ay, b.ax);
      while (t2 <= t1) t2 += 2 * kPi;
      if (gap_from_[t] == gap_to_[t]) t2 = t1 + 2 * kPi;
      if (t2 - t1 > best) {
        best = t2 - t1;
        dir = 0.5 * (t1 + t2);
      }
    }
    const double delta = p_.hs_offset * std::sqrt(nearest_d2());
    return clip_hs(HalfPlane{std::cos(dir), std::sin(dir), delta}, r);
  }

  // Mean nearest-neighbour distance over s and its neighbours (their first kNN entries): a
  // local version of the sample spacing, far less noisy than s's own nearest distance. Only
  // evaluated for samples failing Lemma 5.
  double local_spacing(std::size_t i) const noexcept {
    const index_t* nb = knn_.indices.data() + i * knn_.k;
    double sum = std::sqrt(knn_.dist2[i * knn_.k]);
    int cnt = 1;
    for (int j = 0; j < m_; ++j) {
      const double d = knn_.dist2[static_cast<std::size_t>(nb[j]) * knn_.k];
      if (std::isfinite(d)) {
        sum += std::sqrt(d);
        ++cnt;
      }
    }
    return sum / cnt;
  }

  double nearest_d2() const noexcept {
    for (int j = 0; j < m_; ++j)
      if (d2_[j] > 0) return d2_[j];
    return 0;
  }

  // Point i widened to double (same values as PointView::coord, without the per-coordinate branch).
  void load(std::size_t i, double out[3]) const noexcept {
    const unsigned char* q = base_ + i * stride_;
    if (f64_) {
      std::memcpy(out, q, 3 * sizeof(double));
    } else {
      float f[3];
      std::memcpy(f, q, 3 * sizeof(float));
      for (int d = 0; d < 3; ++d) out[d] = static_cast<double>(f[d]);
    }
  }

  const KnnResult& knn_;
  const Params& p_;
  const unsigned char* base_;
  std::size_t stride_;
  bool f64_;
  RestrictedVoronoiCell cell_;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver_;
  double q_[kMaxCellNeighbours][3];
  double d2_[kMaxCellNeighbours];
  HalfPlane planes_[kMaxCellNeighbours];
  double angle_[kMaxCellNeighbours];
  int order_[kMaxCellNeighbours];
  int gap_from_[kMaxCellNeighbours + 1];
  int gap_to_[kMaxCellNeighbours + 1];
  bool gap_reflex_[kMaxCellNeighbours + 1];
  double z_[kMaxCellNeighbours + 1];
  int zorder_[kMaxCellNeighbours + 1];
  double fx_[kMaxCellNeighbours + 1], fy_[kMaxCellNeighbours + 1], fw_[kMaxCellNeighbours + 1];
  double layer_spacing_ = 0;
  bool layer_diverging_ = false;
  int m_ = 0;
};

}  // namespace

namespace {

LfsResult estimate_lfs_impl(const PointView& points, const KnnResult& knn, const LfsOptions& options, bool check_scale) {
  const std::size_t n = points.size();
  if (knn.size() != n && !(n == 0 && knn.indices.empty()))
    throw Error(ErrorCode::invalid_argument, "estimate_lfs: kNN result has " + std::to_string(knn.size()) +
                                                 " rows for " + std::to_string(n) + " points");
  const std::size_t k = options.k == 0 ? knn.k : options.k;
  if (k > knn.k)
    throw Error(ErrorCode::invalid_argument, "estimate_lfs: options.k = " + std::to_string(k) +
                                                 " exceeds the kNN row width " + std::to_string(knn.k));
  if (n > 0 && (k < 2 || k > static_cast<std::size_t>(kMaxCellNeighbours)))
    throw Error(ErrorCode::invalid_argument, "estimate_lfs: k = " + std::to_string(k) + " outside [2, " +
                                                 std::to_string(kMaxCellNeighbours) + "]");
  if (!(options.max_gap_degrees > 0 && options.max_gap_degrees < 360))
    throw Error(ErrorCode::invalid_argument, "estimate_lfs: max_gap_degrees must be in (0, 360)");
  if (!(options.test_radius_factor >= 0) || !(options.hs_offset >= 0))
    throw Error(ErrorCode::invalid_argument, "estimate_lfs: test_radius_factor and hs_offset must be >= 0");

  if (!(options.layer_gap >= 0) || !(options.layer_separation >= 0) || !(options.layer_phi_factor >= 0) ||
      !(options.layer_drop >= 0) || !(options.layer_max_angle_degrees >= 0 && options.layer_max_angle_degrees < 90) ||
      !(options.layer_diverging_degrees >= 0 && options.layer_diverging_degrees < 90))
    throw Error(ErrorCode::invalid_argument,
                "estimate_lfs: layer_* options must be >= 0 and the layer angles in [0, 90) degrees");

  if (const int e = check_scale ? detail::working_scale_exponent(points) : 0; e != 0) {
    // The predicates multiply squared distances, which overflow or underflow at such scales
    // (core/working_scale.hpp): φ of an exactly scaled copy, its rows' distances recomputed there
    // (the given ones may be inf or 0), lengths scaled back.
    const std::vector<double> xyz = detail::scaled_copy(points, e);
    LfsResult r = estimate_lfs_impl(PointView(xyz.data(), n), detail::rescaled_knn(knn, xyz), options, false);
    for (double& v : r.phi) v = std::ldexp(v, e);
    for (double& v : r.front_distance) v = std::ldexp(v, e);
    return r;
  }

  Params p{};
  p.k = k;
  p.guard = options.boundary_guard;
  p.mode = options.hs_mode;
  p.hs_offset = options.hs_offset;
  p.reflex_threshold = options.max_gap_degrees >= 180.0;
  p.cos_threshold = std::cos(options.max_gap_degrees * kPi / 180.0) - 1e-9;
  p.test_factor2 = options.test_radius_factor * options.test_radius_factor;
  p.min_test = options.min_test_neighbours;
  p.early_exit = options.early_exit;
  p.band = options.boundary_band;
  p.front_mode = options.front_estimate;
  p.layer_guard = options.layer_guard;
  p.layer_gap = options.layer_gap;
  p.layer_phi = options.layer_phi_factor;
  p.layer_drop = options.layer_drop;
  p.layer_sep = options.layer_separation;
  p.layer_max_slope2 = std::pow(std::tan(options.layer_max_angle_degrees * kPi / 180.0), 2);
  p.layer_div_slope2 = std::pow(std::tan(options.layer_diverging_degrees * kPi / 180.0), 2);
  p.max_reach = 0;
  for (int i = 0; i < kSectors; ++i) {
    // Extent of sectors i..i+d = angle(end of i+d) - angle(start of i); 1e-6° covers the rounding
    // of the pseudo-angle at sector borders.
    const double start = pseudo_to_degrees(4.0 * i / kSectors);
    int d = 0;
    while (d < kSectors && pseudo_to_degrees(4.0 * (i + d + 2) / kSectors) - start < options.max_gap_degrees - 1e-6) ++d;
    if (d < kSectors) {
      p.reach_class[d] |= std::uint64_t{1} << i;
      p.max_reach = std::max(p.max_reach, d);
    }
  }

  LfsResult res;
  // ~32 output bytes per point: value-initialising them also takes the first-touch page faults,
  // which cost more than the fill itself, so two tasks share it instead of one serial thread.
  tbb::parallel_invoke(
      [&] {
        res.normals.resize(3 * n);
        res.is_boundary.resize(n);
        res.status.resize(n);
      },
      [&] {
        res.phi.resize(n);
        res.front_distance.resize(n);
      });

  // Diagnostics are integer counts, reduced per block: sums are exact, so any split and join order
  // gives the same totals.
  std::vector<std::uint8_t> mark(p.layer_guard ? n : 0);
  LfsDiagnostics dg = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, std::max<std::size_t>(options.grain, 1)), LfsDiagnostics{},
      [&](const tbb::blocked_range<std::size_t>& range, LfsDiagnostics c) {
        PointWorker worker(points, knn, p);  // ~20 KB scratch, once per block
        for (std::size_t i = range.begin(); i != range.end(); ++i) {
          if (i + 3 < range.end()) worker.prefetch(i + 3);
          const PointResult r = worker.run(i);
          res.phi[i] = r.phi;
          for (int d = 0; d < 3; ++d) res.normals[3 * i + d] = r.normal[d];
          res.is_boundary[i] = r.boundary;
          res.status[i] = r.status;
          res.front_distance[i] = r.front;
          if (p.layer_guard) mark[i] = r.layer;
          count(r, c);
        }
        return c;
      },
      [](LfsDiagnostics a, const LfsDiagnostics& b) {
        merge(b, a);
        return a;
      });
  // Growing the dropped set (see the file comment): Jacobi passes that read the marks of the
  // previous pass only, so the result does not depend on the schedule.
  const std::size_t threshold = options.layer_grow_neighbours;
  for (unsigned pass = 0; pass < options.layer_grow_passes && dg.second_layer_dropped > 0 && threshold > 0; ++pass) {
    std::vector<std::uint8_t> next(mark);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& range) {
      for (std::size_t i = range.begin(); i != range.end(); ++i) {
        if (mark[i] != 0 || !std::isfinite(res.phi[i])) continue;
        const index_t* nb = knn.indices.data() + i * knn.k;
        std::size_t c = 0;
        for (std::size_t j = 0; j < k; ++j) c += nb[j] != invalid_index && mark[nb[j]] == 1;
        if (c >= threshold) next[i] = 1;
      }
    });
    std::size_t added = 0;
    for (std::size_t i = 0; i < n; ++i) {
      if (next[i] != 1 || mark[i] == 1) continue;
      ++added;
      dg.ok -= res.status[i] == CellStatus::ok;
      dg.cut_by_hs -= res.status[i] == CellStatus::cut_by_hs;
      dg.boundary -= res.is_boundary[i];
      ++dg.degenerate;
      ++dg.second_layer_dropped;
      res.phi[i] = std::numeric_limits<double>::quiet_NaN();
      res.status[i] = CellStatus::degenerate;
      res.is_boundary[i] = 0;
      res.front_distance[i] = std::numeric_limits<double>::quiet_NaN();
    }
    mark.swap(next);
    if (added == 0) break;
  }
  dg.points = n;
  res.diagnostics = dg;
  return res;
}

}  // namespace

LfsResult estimate_lfs(const PointView& points, const KnnResult& knn, const LfsOptions& options) {
  return estimate_lfs_impl(points, knn, options, true);
}

LfsResult detail::estimate_lfs_in_range(const PointView& points, const KnnResult& knn, const LfsOptions& options) {
  return estimate_lfs_impl(points, knn, options, false);
}

}  // namespace lfsrecon
