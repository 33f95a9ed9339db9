// The Voronoi cell of a sample s restricted to its (approximate) tangent plane: Vor(s) ∩ T̃_s of
// Scheffer & Vahrenhold, Algorithm 2 step 4, from s's k nearest neighbours (the "1.3-bound" variant).
//
// With s at the origin of the plane, neighbour q_j (3D offset from s) contributes the half-plane
//   { x in plane : x . q'_j <= |q_j|^2 / 2 },  q'_j = projection of q_j onto the plane,
// because for x in the plane |x - q_j|^2 = |x|^2 - 2 x.q'_j + |q_j|^2 (the normal component of q_j
// is orthogonal to x). The right side uses the 3D length: this is Vor(s) cut by the plane, not the
// 2D Voronoi cell of the projected points (pipeline.md §2.1).
//
// Combinatorics are exact: the polygon is a cyclic list of half-plane ids (CCW), vertex t being the
// intersection of lines t and t+1; every inside/outside decision is the exact sign of the 3x3
// determinant on the coefficient rows (predicates.hpp), so the cell is the exact cell of the given
// doubles. Vertex coordinates are constructed in floating point, only for φ and the security radius.
// Exact zeros: a vertex on the new line counts as cut when the line cuts strictly elsewhere (this is
// the symbolic perturbation "new line pushed inwards", side_sos with the newest line highest), and
// a line that only touches the polygon is ignored; so no zero-length edge and no duplicate vertex
// is ever created.
// Complexity: O(m) per clip (m = current vertex count, ~6-10); with the security-radius exit the
// cell of a well-sampled point stops after ~10-14 of 16 neighbours.
// Memory: fixed-size arrays inside RestrictedVoronoiCell (~12 KB), no heap allocation.
// Thread safety: a cell object is single-threaded scratch; use one per thread.
#pragma once
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "lfsrecon/lfs/predicates.hpp"

namespace lfsrecon {

/// Largest neighbour count the fixed-size cell accepts (estimate_lfs throws above it).
inline constexpr int kMaxCellNeighbours = 96;
/// Half-planes a cell can hold: 4 box sides, the neighbours, and a few restriction lines (H_s).
inline constexpr int kMaxCellPlanes = kMaxCellNeighbours + 8;

enum class ClipOutcome : unsigned char {
  unchanged,  ///< the half-plane does not cut the cell (possibly touches it)
  clipped,    ///< part of the cell was removed
  invalid,    ///< inconsistent input (b < 0, capacity exceeded, non-convex sign pattern)
};

/// One polygon vertex: the defining lines are implicit (positions t, t+1); the cached numerators
/// N and denominator D give v = N / D, and P* are the permanents used by the error filter.
// No default member initialisers: scratch arrays of these must not be zero-filled per clip.
struct CellVertex {
  double x, y;  ///< constructed coordinates (floating point)
  double nx, ny, d;
  double pnx, pny, pd;
  double radius_upper;  ///< certified upper bound on the exact |v|
};

class RestrictedVoronoiCell {
 public:
  /// Starts from the square [-half_size, half_size]^2 (half-plane ids 0..3; half_size > 0).
  void reset(double half_size) noexcept {
    cur_ = 0;
    plane_count_ = 0;
    const detail::HalfPlane box[4] = {{1, 0, half_size}, {0, 1, half_size}, {-1, 0, half_size}, {0, -1, half_size}};
    for (const auto& h : box) planes_[plane_count_++] = h;
    size_ = 4;
    Soa& c = buf_[0];
    for (int t = 0; t < 4; ++t) c.line[t] = static_cast<std::uint16_t>(t);
    // make_vertex of the corners (lines t, t+1) evaluates to D = 1, N = (+-h, +-h), P = (1, h, h):
    // every product is +-1, +-h or +-0, each difference has one zero operand, so the four corners
    // differ only in the signs of N and share one ru. Building corner 0 and mirroring it saves
    // three square roots and divisions per sample; the values are those make_vertex gives. For an
    // h outside the precondition (0, negative, inf, NaN) they still are, up to the signs of zeros
    // and NaNs, which no comparison, product sign or square distinguishes.
    make_vertex(0, 1, c, 0);
    constexpr double sx[4] = {1, -1, -1, 1}, sy[4] = {1, 1, -1, -1};
    for (int t = 1; t < 4; ++t) {
      c.nx[t] = sx[t] * c.nx[0];
      c.ny[t] = sy[t] * c.ny[0];
      c.d[t] = c.d[0];
      c.pnx[t] = c.pnx[0];
      c.pny[t] = c.pny[0];
      c.pd[t] = c.pd[0];
      c.ru[t] = c.ru[0];
    }
    const double up = c.ru[0] > 0 ? c.ru[0] : 0;
    radius2_upper_ = up * up * (1.0 + 1e-14);
  }

  /// Clips by {x : h.ax x + h.ay y <= h.b}. Requires h.b >= 0: s inside or on the line (b = 0 is
  /// used for H_s lines through s; a cell containing s in its interior keeps positive area).
  ClipOutcome clip(const detail::HalfPlane& h) noexcept {
    if (!(h.b >= 0) || plane_count_ >= kMaxCellPlanes) return ClipOutcome::invalid;
    const int k = plane_count_;
    planes_[k] = h;
    // Fast rejection: the line lies farther from s than every vertex (certified bound).
    const double a2 = h.ax * h.ax + h.ay * h.ay;
    if (h.b * h.b > radius2_upper_ * a2 * (1.0 + 1e-12)) return ClipOutcome::unchanged;
    int t0 = 0, t1 = 0;
    const ClipOutcome o = size_ <= 64 ? cut_run<1>(h, t0, t1) : cut_run<2>(h, t0, t1);
    return o == ClipOutcome::clipped ? rebuild(t0, t1, k) : o;
  }

  [[nodiscard]] int size() const noexcept { return size_; }
  /// Vertex t (between edges t and t+1), coordinates constructed on demand from the cached N, D.
  [[nodiscard]] CellVertex vertex(int t) const noexcept {
    const Soa& c = buf_[cur_];
    return CellVertex{c.nx[t] / c.d[t], c.ny[t] / c.d[t], c.nx[t], c.ny[t], c.d[t], c.pnx[t], c.pny[t], c.pd[t], c.ru[t]};
  }
  /// Half-plane id of edge t (the edge from vertex t-1 to vertex t); ids 0..3 are box sides,
  /// then the clipping half-planes in the order they cut the cell (ids of non-cutting ones are reused).
  [[nodiscard]] int edge_plane(int t) const noexcept { return buf_[cur_].line[t]; }
  [[nodiscard]] const detail::HalfPlane& plane(int id) const noexcept { return planes_[id]; }
  /// True while some box side is still an edge: the neighbours did not bound the cell.
  [[nodiscard]] bool touches_box() const noexcept {
    for (int t = 0; t < size_; ++t)
      if (buf_[cur_].line[t] < 4) return true;
    return false;
  }
  /// Squared distance from s to the furthest constructed vertex (φ² before any restriction).
  /// Computed on demand (O(size)): clipping only maintains the certified bound below.
  [[nodiscard]] double max_radius2() const noexcept {
    const Soa& c = buf_[cur_];
    double r2 = 0;
    for (int t = 0; t < size_; ++t) {
      const double x = c.nx[t] / c.d[t], y = c.ny[t] / c.d[t];
      const double d2 = x * x + y * y;
      r2 = d2 > r2 ? d2 : r2;
    }
    return r2;
  }
  /// Certified upper bound on the exact squared radius (includes the construction error).
  [[nodiscard]] double radius2_upper() const noexcept { return radius2_upper_; }

 private:
  // The polygon as parallel arrays (struct of arrays), so that the side test of a clip runs as one
  // branch-free loop over contiguous doubles; line[t] is the id of edge t. Slot size_ is a padding
  // slot with nx = ny = d = 0, written by every rebuild (reset leaves size 4): the side test reads
  // vertices in pairs, so for an odd size it reads that slot, where det = 0 sets neither sign bit
  // (0 > bound and 0 < -bound both fail for any bound >= 0, and for NaN). Its pnx, pny, pd hold
  // an earlier vertex's values or the zeros of construction. A polygon has at most kMaxCellPlanes
  // vertices, hence the one extra slot.
  static constexpr int kSlots = kMaxCellPlanes + 1;
  struct Soa {
    double nx[kSlots], ny[kSlots], d[kSlots];
    double pnx[kSlots], pny[kSlots], pd[kSlots];
    double ru[kSlots];  // certified upper bound on the exact |v|
    std::uint16_t line[kSlots];
  };

  // Signs of a_k . v - b_k, negated (inside / outside), use the cached N, D:
  // det3(i,j,k) = b_k D - (a_kx N_x + a_ky N_y), with D = D(i,j) > 0 for consecutive CCW edges.
  // Filter: N and D carry errors <= (2u+u^2) P; three products and two sums add <= 3u (1+3u) of
  // the same permanent, so 6u * fl(PERM) bounds the error as in detail::det3_value; the exact
  // predicate decides the rare vertex the filter leaves open.

  // The signs as bit masks of W 64-bit words (bit t = vertex t): W = 1 for polygons of <= 64
  // vertices (all but adversarial inputs), W = 2 up to kMaxCellPlanes. Filled two vertices per SSE2
  // step, and the cut run found by bit operations instead of scans whose data-dependent exits were
  // mispredicted about three times per clip. For W = 1 every word index and cross-word carry below
  // folds away at compile time.
  static_assert(kMaxCellPlanes <= 128, "two mask words");
  // Returns `clipped` with the run to remove (t0 = last kept vertex before it, t1 = its last
  // vertex) for rebuild, or the final outcome.
  template <int W>
  ClipOutcome cut_run(const detail::HalfPlane& h, int& t0, int& t1) noexcept {
    const Soa& c = buf_[cur_];
    const int n = size_;
    const double kb = h.b, kx = h.ax, ky = h.ay;
    const double akb = std::fabs(kb), akx = std::fabs(kx), aky = std::fabs(ky);
    // Bits of vertices 0 .. n-1 per word; the last word holds vertex n-1 at bit `top`.
    const int top = n - 1 - 64 * (W - 1);
    std::uint64_t full[W];
    for (int w = 0; w + 1 < W; ++w) full[w] = ~std::uint64_t{0};
    full[W - 1] = top == 63 ? ~std::uint64_t{0} : (std::uint64_t{2} << top) - 1;
    std::uint64_t in[W] = {}, ou[W] = {};  // strictly inside / strictly outside
#if defined(__SSE2__)
    // For odd n the last step also reads the zero padding slot n, which sets no bit.
    const __m128d vb = _mm_set1_pd(kb), vx = _mm_set1_pd(kx), vy = _mm_set1_pd(ky);
    const __m128d ab = _mm_set1_pd(akb), ax = _mm_set1_pd(akx), ay = _mm_set1_pd(aky);
    const __m128d six_u = _mm_set1_pd(6.0 * detail::kEps);
    for (int t = 0; t < n; t += 2) {
      const __m128d det = _mm_sub_pd(_mm_mul_pd(vb, _mm_loadu_pd(c.d + t)),
                                     _mm_add_pd(_mm_mul_pd(vx, _mm_loadu_pd(c.nx + t)),
                                                _mm_mul_pd(vy, _mm_loadu_pd(c.ny + t))));
      const __m128d perm = _mm_add_pd(_mm_add_pd(_mm_mul_pd(ab, _mm_loadu_pd(c.pd + t)),
                                                 _mm_mul_pd(ax, _mm_loadu_pd(c.pnx + t))),
                                      _mm_mul_pd(ay, _mm_loadu_pd(c.pny + t)));
      const __m128d bound = _mm_mul_pd(six_u, perm);
      const int w = W == 1 ? 0 : t >> 6, b = W == 1 ? t : t & 63;  // a pair never straddles words
      in[w] |= static_cast<std::uint64_t>(_mm_movemask_pd(_mm_cmpgt_pd(det, bound))) << b;
      ou[w] |= static_cast<std::uint64_t>(_mm_movemask_pd(_mm_cmplt_pd(det, _mm_xor_pd(bound, _mm_set1_pd(-0.0)))))
               << b;
    }
#else
    for (int t = 0; t < n; ++t) {
      const double det = kb * c.d[t] - (kx * c.nx[t] + ky * c.ny[t]);
      const double bound = 6.0 * detail::kEps * (akb * c.pd[t] + akx * c.pnx[t] + aky * c.pny[t]);
      const int w = W == 1 ? 0 : t >> 6, b = W == 1 ? t : t & 63;
      in[w] |= static_cast<std::uint64_t>(det > bound) << b;
      ou[w] |= static_cast<std::uint64_t>(-det > bound) << b;
    }
#endif
    // The filter's undecided vertices: exact predicate.
    for (int w = 0; w < W; ++w)
      for (std::uint64_t open = full[w] & ~(in[w] | ou[w]); open != 0; open &= open - 1) {
        const int b = __builtin_ctzll(open), t = 64 * w + b;
        const int i = c.line[t], j = c.line[t + 1 == n ? 0 : t + 1];
        const int sg = detail::det3_sign_exact(planes_[i], planes_[j], h);
        in[w] |= static_cast<std::uint64_t>(sg > 0) << b;
        ou[w] |= static_cast<std::uint64_t>(sg < 0) << b;
      }
    std::uint64_t any_in = 0, any_out = 0;
    for (int w = 0; w < W; ++w) {
      any_in |= in[w];
      any_out |= ou[w];
    }
    if (any_out == 0) return ClipOutcome::unchanged;  // no vertex strictly outside: at most touching
    if (any_in == 0) return ClipOutcome::invalid;     // no vertex strictly inside: would leave no area
    // Vertices on the line join the cut (perturbation "new line inwards"): the cut is the run of
    // vertices not strictly inside, and a convex polygon has exactly one such run. Its first vertex
    // has an inside predecessor (in rotated up by one, cyclically in n bits), its last an inside
    // successor (rotated down).
    std::uint64_t first[W], last[W];
    bool several = false;
    for (int w = 0; w < W; ++w) {
      const std::uint64_t cut = full[w] & ~in[w];
      const std::uint64_t carry_up = w > 0 ? in[w - 1] >> 63 : in[W - 1] >> top;
      const std::uint64_t carry_down = w + 1 < W ? in[w + 1] << 63 : in[0] << top;  // beyond n: cut off by full
      first[w] = cut & (((in[w] << 1) | carry_up) & full[w]);
      last[w] = cut & (((in[w] >> 1) | carry_down) & full[w]);
      several |= (first[w] & (first[w] - 1)) != 0;
      if constexpr (W > 1) several |= w > 0 && first[w] != 0 && first[0] != 0;
    }
    if (several) return ClipOutcome::invalid;
    const int f = lowest_bit<W>(first);
    t0 = f == 0 ? n - 1 : f - 1;
    t1 = lowest_bit<W>(last);
    return ClipOutcome::clipped;
  }

  /// Index of the lowest set bit of a nonzero W-word mask.
  template <int W>
  static int lowest_bit(const std::uint64_t (&m)[W]) noexcept {
    if constexpr (W == 1) {
      return __builtin_ctzll(m[0]);
    } else {
      static_assert(W == 2);
      return m[0] != 0 ? __builtin_ctzll(m[0]) : 64 + __builtin_ctzll(m[1]);
    }
  }

  // Removes vertices t0+1 .. t1 (cyclic) and closes the cycle with line k: the new cycle is
  // line[t1+1] ... line[t0+1] (kept vertices t1+1 .. t0), then k, written into the other
  // ping-pong buffer starting at old vertex t1+1 (callers walk the cycle from index 0).
  ClipOutcome rebuild(int t0, int t1, int k) noexcept {
    const Soa& c = buf_[cur_];
    Soa& o = buf_[1 - cur_];
    const int n = size_;
    int m = 0;
    double up = 0;
    // One loop of known length with a select for the wrap: a single exit branch per clip (the
    // scan to t0 with a wrap test mispredicted more often).
    const int a = t1 + 1 == n ? 0 : t1 + 1;
    const int kept = t0 - a + 1 + (t0 < a ? n : 0);
    for (int q = 0; q < kept; ++q, ++m) {
      const int e = a + q < n ? a + q : a + q - n;
      o.line[m] = c.line[e];
      o.nx[m] = c.nx[e];
      o.ny[m] = c.ny[e];
      o.d[m] = c.d[e];
      o.pnx[m] = c.pnx[e];
      o.pny[m] = c.pny[e];
      o.pd[m] = c.pd[e];
      o.ru[m] = c.ru[e];
      up = c.ru[e] > up ? c.ru[e] : up;
    }
    const std::uint16_t cut_a = c.line[t0 + 1 == n ? 0 : t0 + 1];
    const std::uint16_t cut_b = c.line[a];
    o.line[m] = cut_a;
    make_vertex(cut_a, static_cast<std::uint16_t>(k), o, m);
    up = o.ru[m] > up ? o.ru[m] : up;
    ++m;
    o.line[m] = static_cast<std::uint16_t>(k);
    make_vertex(static_cast<std::uint16_t>(k), cut_b, o, m);
    up = o.ru[m] > up ? o.ru[m] : up;
    ++m;
    o.nx[m] = o.ny[m] = o.d[m] = 0.0;  // the padding slot (see Soa)
    cur_ = 1 - cur_;
    size_ = m;
    ++plane_count_;
    radius2_upper_ = up * up * (1.0 + 1e-14);
    return ClipOutcome::clipped;
  }

  void make_vertex(std::uint16_t i, std::uint16_t j, Soa& out, int t) const noexcept {
    const detail::HalfPlane& p = planes_[i];
    const detail::HalfPlane& q = planes_[j];
    const double dl = p.ax * q.ay, dr = p.ay * q.ax;
    const double xl = p.b * q.ay, xr = q.b * p.ay;
    const double yl = p.ax * q.b, yr = q.ax * p.b;
    const double d = dl - dr, nx = xl - xr, ny = yl - yr;
    const double pd = std::fabs(dl) + std::fabs(dr), pnx = std::fabs(xl) + std::fabs(xr),
                 pny = std::fabs(yl) + std::fabs(yr);
    out.d[t] = d;
    out.nx[t] = nx;
    out.ny[t] = ny;
    out.pd[t] = pd;
    out.pnx[t] = pnx;
    out.pny[t] = pny;
    // |v| = |N| / |D| with |N - N^| <= eN, |D - D^| <= eD (3u P, see det2_sign). The factor
    // (1 + 1e-14) absorbs the ~10 roundings of this bound's own evaluation (each <= 1.1e-16).
    const double e_n = 3.0 * detail::kEps * (pnx + pny);
    const double e_d = 3.0 * detail::kEps * pd;
    const double den = std::fabs(d) - e_d;
    out.ru[t] = den > 0 ? (std::sqrt(nx * nx + ny * ny) + e_n) / den * (1.0 + 1e-14)
                        : std::numeric_limits<double>::infinity();
  }

  std::array<detail::HalfPlane, kMaxCellPlanes> planes_{};
  Soa buf_[2]{};  // ping-pong pair: a clip writes the new polygon into the other buffer
  int cur_ = 0;   // current buffer
  int plane_count_ = 0;
  int size_ = 0;
  double radius2_upper_ = 0;
};

/// Result of clipping a cell by a distance-sorted neighbour list.
struct CellClipStats {
  int processed = 0;       ///< neighbours examined before the exit (or all)
  int cuts = 0;            ///< neighbours that removed part of the cell
  bool certified = false;  ///< the security-radius exit triggered: no further neighbour can cut
  bool invalid = false;    ///< some half-plane was rejected (b < 0 or inconsistent signs)
};

/// Clips `cell` by the half-planes of neighbours sorted by non-decreasing 3D distance
/// (plane j = (q'_j, |q_j|^2 / 2), so |q_j|^2 = 2 b_j). Neighbours with b == 0 (coincident points)
/// are skipped. With `early_exit`, stops at the first j with |q_j|^2 > 4 R_up^2 (1 + 1e-12):
// Why the exit is exact: line j lies at distance b_j / |q'_j| >= |q_j| / 2 from s (projection never
// lengthens; with an orthonormal basis to ~1e-15 and b rounded, the computed coefficients still
// satisfy it to within 1e-13 relative), and the list is sorted, so every later line is at distance
// >= |q_j| / 2 (1 - 1e-13) > R_up >= the exact cell radius: none of them can touch the cell. The
// margin 1e-12 only has to cover those 1e-13 effects because R_up already bounds the vertex
// construction error; 4.1 (geogram) is not needed since tangent lines are harmless here.
inline CellClipStats clip_by_neighbours(RestrictedVoronoiCell& cell, std::span<const detail::HalfPlane> planes,
                                        bool early_exit) noexcept {
  CellClipStats st;
  for (const detail::HalfPlane& h : planes) {
    if (early_exit && 2.0 * h.b > 4.0 * cell.radius2_upper() * (1.0 + 1e-12)) {
      st.certified = true;
      return st;
    }
    ++st.processed;
    if (h.b == 0.0) continue;
    const ClipOutcome o = cell.clip(h);
    st.cuts += o == ClipOutcome::clipped;
    st.invalid |= o == ClipOutcome::invalid;
  }
  // All neighbours used: certified only if the exit test would have fired on a further neighbour
  // at the k-th distance -- unknown, so report "not certified" (pipeline.md §5).
  return st;
}

}  // namespace lfsrecon
