// estimate_lfs: φ(s) ≈ ε·lfs(s) by Scheffer & Vahrenhold's Algorithm 2 with the boundary guard H_s
// (contract in lfsrecon/lfs/estimate_lfs.hpp; design in pipeline.md §2.1).
// Complexity: O(n k); per point a PCA (closed-form 3x3 eigen solve), k projections, ~10 exact clips.
// Thread safety: reentrant; one parallel_for over point blocks, per-block scratch on the stack,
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
#include "lfsrecon/lfs/estimate_lfs.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/lfs/restricted_voronoi_cell.hpp"

namespace lfsrecon {
namespace {

using detail::HalfPlane;

constexpr double kPi = 3.14159265358979323846;

// Per-point diagnostic bits, reduced after the parallel loop.
enum : std::uint8_t {
  kFailedLemma5 = 1,
  kUnbounded = 2,
  kUnboundedAfterHs = 4,
  kUncertified = 8,
  kPcaFallback = 16,
  kInvalidClip = 32,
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
};

// Pseudo-angle in [0, 4): monotone in the polar angle, no trigonometry (sorting only).
inline double pseudo_angle(double x, double y) noexcept {
  const double r = x / (std::fabs(x) + std::fabs(y));
  return y >= 0 ? 1.0 - r : 3.0 + r;
}

struct PointResult {
  double phi;
  float normal[3];
  std::uint8_t boundary;
  CellStatus status;
  std::uint8_t bits;
  std::uint8_t processed;
  double front;
};

class PointWorker {
 public:
  PointWorker(const PointView& points, const KnnResult& knn, const Params& p) : points_(points), knn_(knn), p_(p) {}

  PointResult run(std::size_t i) noexcept {
    PointResult r{std::numeric_limits<double>::quiet_NaN(), {0, 0, 0}, 0, CellStatus::degenerate, 0, 0,
                  std::numeric_limits<double>::quiet_NaN()};
    const double sx = points_.coord(i, 0), sy = points_.coord(i, 1), sz = points_.coord(i, 2);
    const index_t* nb = knn_.indices.data() + i * knn_.k;
    int m = 0, distinct = 0;
    for (std::size_t j = 0; j < p_.k; ++j) {
      const index_t idx = nb[j];
      if (idx == invalid_index) break;
      // Offsets relative to s, squared length exactly as the kNN contract computes it: the
      // cell depends only on differences, which makes it translation- and scale-covariant.
      const double dx = points_.coord(idx, 0) - sx, dy = points_.coord(idx, 1) - sy, dz = points_.coord(idx, 2) - sz;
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
    Eigen::Vector3d c(0, 0, 0);
    for (int j = 0; j < m; ++j) c += Eigen::Vector3d(q_[j][0], q_[j][1], q_[j][2]);
    c /= static_cast<double>(m + 1);
    Eigen::Matrix3d cov = c * c.transpose();  // s itself at the origin
    for (int j = 0; j < m; ++j) {
      const Eigen::Vector3d d = Eigen::Vector3d(q_[j][0], q_[j][1], q_[j][2]) - c;
      cov += d * d.transpose();
    }
    solver_.computeDirect(cov);
    Eigen::Vector3d ev = solver_.eigenvalues();
    if (!(ev(1) - ev(0) >= 1e-3 * ev(2))) {
      solver_.compute(cov);
      ev = solver_.eigenvalues();
      r.bits |= kPcaFallback;
    }
    if (!(ev(2) > 0) || !(ev(1) > 1e-12 * ev(2))) return r;  // collinear neighbourhood
    Eigen::Vector3d n = solver_.eigenvectors().col(0).normalized();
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
      gaps = nt;
    } else {
      for (int a = 0; a < nt; ++a) {
        const int g = order_[a], h = order_[(a + 1) % nt];
        if (gap_too_wide(g, h, a == nt - 1)) {
          gap_from_[gaps] = g;
          gap_to_[gaps] = h;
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
    for (int t = 0; t < gaps; ++t) front = std::min(front, chord_distance(gap_from_[t], gap_to_[t]));
    r.front = front;
    const double band = p_.band * std::sqrt(nearest_d2());
    r.boundary = static_cast<std::uint8_t>(unbounded || (failed && front <= band));

    bool cut = false;
    if (p_.guard && r.boundary && gaps > 0) {
      if (p_.mode == HsMode::gap_chord) {
        for (int t = 0; t < gaps; ++t) cut |= apply_chord(gap_from_[t], gap_to_[t], r);
      } else {
        cut |= apply_bisector(gaps, r);
      }
      if (cell_.touches_box()) r.bits |= kUnboundedAfterHs;
    } else if (unbounded) {
      r.bits |= kUnboundedAfterHs;
    }
    r.phi = std::sqrt(cell_.max_radius2());
    r.status = cut ? CellStatus::cut_by_hs : CellStatus::ok;
    return r;
  }

 private:
  // Angle from direction g to the next direction h (CCW) exceeds the threshold?
  bool gap_too_wide(int g, int h, bool wrap) const noexcept {
    const HalfPlane& a = planes_[g];
    const HalfPlane& b = planes_[h];
    if (wrap && angle_[g] == angle_[h] && g != h) {
      // Same pseudo-angle at both ends of the cyclic order: all directions coincide up to
      // rounding of the pseudo-angle, or this wrap pair spans the full turn.
      // The full turn is the only reading consistent with the sorted order being one direction.
      return true;
    }
    const double cross = a.ax * b.ay - a.ay * b.ax;
    const double dot = a.ax * b.ax + a.ay * b.ay;
    if (cross < 0) return true;                // more than 180°
    if (p_.reflex_threshold) return false;     // threshold >= 180°: only reflex gaps fail
    if (cross == 0) return dot < 0;            // exactly 0° or 180°
    const double len = std::sqrt((a.ax * a.ax + a.ay * a.ay) * (b.ax * b.ax + b.ay * b.ay));
    return dot < p_.cos_threshold * len;
  }

  double chord_distance(int g, int h) const noexcept {
    const double g1x = planes_[g].ax, g1y = planes_[g].ay, g2x = planes_[h].ax, g2y = planes_[h].ay;
    const double c = g1x * g2y - g1y * g2x;
    if (g == h || !(c > 0)) return 0.0;
    return c / std::hypot(g2x - g1x, g2y - g1y);
  }

  bool clip_hs(const HalfPlane& h, PointResult& r) noexcept {
    const ClipOutcome o = cell_.clip(h);
    if (o == ClipOutcome::invalid) r.bits |= kInvalidClip;
    return o == ClipOutcome::clipped;
  }

  bool apply_chord(int g, int h, PointResult& r) noexcept {
    const double g1x = planes_[g].ax, g1y = planes_[g].ay, g2x = planes_[h].ax, g2y = planes_[h].ay;
    const double c = g1x * g2y - g1y * g2x;
    if (g == h || (c == 0 && g1x * g2x + g1y * g2y > 0)) {
      // The gap is the full turn (one sample direction): keep the half-plane towards it.
      return clip_hs(HalfPlane{-g1x, -g1y, 0.0}, r);
    }
    if (c > 0) {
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

  double nearest_d2() const noexcept {
    for (int j = 0; j < m_; ++j)
      if (d2_[j] > 0) return d2_[j];
    return 0;
  }

  const PointView& points_;
  const KnnResult& knn_;
  const Params& p_;
  RestrictedVoronoiCell cell_;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver_;
  double q_[kMaxCellNeighbours][3];
  double d2_[kMaxCellNeighbours];
  HalfPlane planes_[kMaxCellNeighbours];
  double angle_[kMaxCellNeighbours];
  int order_[kMaxCellNeighbours];
  int gap_from_[kMaxCellNeighbours + 1];
  int gap_to_[kMaxCellNeighbours + 1];
  int m_ = 0;
};

}  // namespace

LfsResult estimate_lfs(const PointView& points, const KnnResult& knn, const LfsOptions& options) {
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

  LfsResult res;
  res.phi.resize(n);
  res.normals.resize(3 * n);
  res.is_boundary.resize(n);
  res.status.resize(n);
  res.front_distance.resize(n);
  std::vector<std::uint8_t> bits(n), processed(n);

  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, std::max<std::size_t>(options.grain, 1)),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      PointWorker worker(points, knn, p);  // ~20 KB scratch, once per block
                      for (std::size_t i = range.begin(); i != range.end(); ++i) {
                        const PointResult r = worker.run(i);
                        res.phi[i] = r.phi;
                        for (int d = 0; d < 3; ++d) res.normals[3 * i + d] = r.normal[d];
                        res.is_boundary[i] = r.boundary;
                        res.status[i] = r.status;
                        res.front_distance[i] = r.front;
                        bits[i] = r.bits;
                        processed[i] = r.processed;
                      }
                    });

  LfsDiagnostics& dg = res.diagnostics;
  dg.points = n;
  for (std::size_t i = 0; i < n; ++i) {
    dg.ok += res.status[i] == CellStatus::ok;
    dg.cut_by_hs += res.status[i] == CellStatus::cut_by_hs;
    dg.degenerate += res.status[i] == CellStatus::degenerate;
    dg.boundary += res.is_boundary[i];
    dg.failed_lemma5 += (bits[i] & kFailedLemma5) != 0;
    dg.unbounded += (bits[i] & kUnbounded) != 0;
    dg.unbounded_after_hs += (bits[i] & kUnboundedAfterHs) != 0;
    dg.uncertified += (bits[i] & kUncertified) != 0 && res.status[i] != CellStatus::degenerate;
    dg.pca_fallback += (bits[i] & kPcaFallback) != 0;
    dg.invalid_clips += (bits[i] & kInvalidClip) != 0;
    dg.neighbours_processed += processed[i];
  }
  return res;
}

}  // namespace lfsrecon
