// Exact geometric predicates for the restricted-Voronoi-cell clipping (pipeline.md §5).
//
// What: signs of orient2d, of the 2x2 determinant det2(a, b) = a_x b_y - a_y b_x, and of the 3x3
// determinant on half-plane rows (a_x, a_y, b) that decides on which side of line k the
// intersection of lines i and j lies. Each is a semi-static filter (one floating-point evaluation
// plus an a-priori error bound derived below) with an exact fallback on Shewchuk-style
// floating-point expansions, so the sign is that of the exact real value of the expression on the
// double inputs. `side_sos` adds a deterministic symbolic perturbation for exact zeros.
// Contract: inputs finite, and no product of inputs (or of an input with a 2x2 minor) underflows
// below 2^-969 or overflows; the lfs stage works on offsets relative to the sample, whose magnitudes
// (about 1e-12 .. 1e12 in practice) are far inside that range.
// Cost: O(1); the exact path touches at most 24 expansion components on the stack.
// Thread safety: pure functions.
//
// Why no std::fma: the project builds with -ffp-contract=off for bit-identical results, and
// two_product below is the error-free Dekker/Veltkamp product, exact without an FMA unit.
#pragma once
#include <cmath>
#include <cstdint>

namespace lfsrecon::detail {

/// Unit roundoff u = 2^-53 of IEEE double with round-to-nearest.
inline constexpr double kEps = 0x1p-53;
/// Veltkamp splitter 2^27 + 1 splits a 53-bit significand into two 26-bit halves.
inline constexpr double kSplitter = 134217729.0;

// ---- error-free transformations (Shewchuk 1997, Theorems 6-7 and 17-18) ----

/// x + y == a + b exactly, x = fl(a + b).
inline void two_sum(double a, double b, double& x, double& y) noexcept {
  x = a + b;
  const double bv = x - a;
  const double av = x - bv;
  y = (a - av) + (b - bv);
}

inline void split(double a, double& hi, double& lo) noexcept {
  const double c = kSplitter * a;
  const double abig = c - a;
  hi = c - abig;
  lo = a - hi;
}

/// x + y == a * b exactly, x = fl(a * b).
inline void two_product(double a, double b, double& x, double& y) noexcept {
  x = a * b;
  double ahi, alo, bhi, blo;
  split(a, ahi, alo);
  split(b, bhi, blo);
  const double err1 = x - ahi * bhi;
  const double err2 = err1 - alo * bhi;
  const double err3 = err2 - ahi * blo;
  y = alo * blo - err3;
}

/// A nonoverlapping expansion, components in increasing magnitude, zeros eliminated.
template <int N>
struct Expansion {
  double c[N];
  int n = 0;
  /// Sign of the represented value: the largest component carries it.
  [[nodiscard]] int sign() const noexcept { return n == 0 ? 0 : (c[n - 1] > 0 ? 1 : -1); }
};

/// h = e + b (Shewchuk's GROW-EXPANSION with zero elimination). Requires N >= e.n + 1.
template <int N, int M>
inline void grow(const Expansion<M>& e, double b, Expansion<N>& h) noexcept {
  static_assert(N >= M + 1);
  double q = b;
  h.n = 0;
  for (int i = 0; i < e.n; ++i) {
    double qn, hh;
    two_sum(q, e.c[i], qn, hh);
    q = qn;
    if (hh != 0.0) h.c[h.n++] = hh;
  }
  if (q != 0.0) h.c[h.n++] = q;
}

/// h = e + f by repeated growth: O(|e||f|) but only used on the rare exact path with tiny sizes.
template <int N, int M, int K>
inline void add(const Expansion<M>& e, const Expansion<K>& f, Expansion<N>& h) noexcept {
  static_assert(N >= M + K);
  Expansion<N> t;
  t.n = e.n;
  for (int i = 0; i < e.n; ++i) t.c[i] = e.c[i];
  for (int j = 0; j < f.n; ++j) {
    Expansion<N> u;
    u.n = 0;
    double q = f.c[j];
    for (int i = 0; i < t.n; ++i) {
      double qn, hh;
      two_sum(q, t.c[i], qn, hh);
      q = qn;
      if (hh != 0.0) u.c[u.n++] = hh;
    }
    if (q != 0.0) u.c[u.n++] = q;
    t = u;
  }
  h = t;
}

/// h = b * e (Shewchuk's SCALE-EXPANSION with zero elimination).
template <int N, int M>
inline void scale(const Expansion<M>& e, double b, Expansion<N>& h) noexcept {
  static_assert(N >= 2 * M);
  h.n = 0;
  if (e.n == 0 || b == 0.0) return;
  double q, hh;
  two_product(e.c[0], b, q, hh);
  if (hh != 0.0) h.c[h.n++] = hh;
  for (int i = 1; i < e.n; ++i) {
    double p1, p0;
    two_product(e.c[i], b, p1, p0);
    double s, t;
    two_sum(q, p0, s, t);
    if (t != 0.0) h.c[h.n++] = t;
    two_sum(p1, s, q, t);
    if (t != 0.0) h.c[h.n++] = t;
  }
  if (q != 0.0) h.c[h.n++] = q;
}

/// Exact a*b - c*d as an expansion of at most 4 components.
inline Expansion<4> exact_cross(double a, double b, double c, double d) noexcept {
  double p1, p0, r1, r0;
  two_product(a, b, p1, p0);
  two_product(-c, d, r1, r0);
  Expansion<2> e, f;
  e.n = 0;
  f.n = 0;
  if (p0 != 0.0) e.c[e.n++] = p0;
  if (p1 != 0.0) e.c[e.n++] = p1;
  if (r0 != 0.0) f.c[f.n++] = r0;
  if (r1 != 0.0) f.c[f.n++] = r1;
  Expansion<4> h;
  add(e, f, h);
  return h;
}

inline int sign_of(double v) noexcept { return (v > 0) - (v < 0); }

// ---- predicates ----

/// Sign of a_x b_y - a_y b_x, exactly.
// Filter: with P = |a_x b_y| + |a_y b_x|, each product and the difference round once, so
// |fl(det) - det| <= (2u + u^2) P; P itself is computed with relative error <= 2u, and the bound's
// own product rounds once: 3u * fl(P) covers all of it.
inline int det2_sign(double ax, double ay, double bx, double by) noexcept {
  const double l = ax * by;
  const double r = ay * bx;
  const double det = l - r;
  const double bound = 3.0 * kEps * (std::fabs(l) + std::fabs(r));
  if (det > bound) return 1;
  if (-det > bound) return -1;
  return exact_cross(ax, by, ay, bx).sign();
}

/// Sign of orient2d(a, b, c): +1 when a, b, c turn counter-clockwise.
// Filter: Shewchuk's ccwerrboundA = (3u + 16u^2) on the permanent of the difference form.
inline int orient2d(double ax, double ay, double bx, double by, double cx, double cy) noexcept {
  const double l = (ax - cx) * (by - cy);
  const double r = (ay - cy) * (bx - cx);
  const double det = l - r;
  const double bound = (3.0 * kEps + 16.0 * kEps * kEps) * (std::fabs(l) + std::fabs(r));
  if (det > bound) return 1;
  if (-det > bound) return -1;
  // Exact: expand to the difference-free form ax by - ay bx + bx cy - by cx + cx ay - cy ax.
  const Expansion<4> t1 = exact_cross(ax, by, ay, bx);
  const Expansion<4> t2 = exact_cross(bx, cy, by, cx);
  const Expansion<4> t3 = exact_cross(cx, ay, cy, ax);
  Expansion<8> s;
  add(t1, t2, s);
  Expansion<12> all;
  add(s, t3, all);
  return all.sign();
}

/// One half-plane {x : a . x <= b} in the tangent plane; rows of the 3x3 predicate.
struct HalfPlane {
  double ax = 0, ay = 0, b = 0;
};

/// Sign of det [[i.ax, i.ay, i.b], [j.ax, j.ay, j.b], [k.ax, k.ay, k.b]], exactly.
// Cofactor form along the b column: det = b_i D(j,k) - b_j D(i,k) + b_k D(i,j), D = det2 of the
// normals. Filter: each minor D has error <= (2u + u^2) P_D (see det2_sign); scaling by b adds one
// rounding, |err(b D)| <= (3u + 3u^2 + u^3) |b| P_D; the two additions add u * (sum of |terms|) each,
// so |err| <= (5u + O(u^2)) * PERM with PERM = sum |b| P_D. PERM is computed with relative error
// <= 4u and the final product rounds once; 6u * fl(PERM) exceeds the total because the slack
// u * PERM dominates every O(u^2) term (u^2 terms have coefficients < 100 and u < 1e-16).
inline double det3_value(const HalfPlane& i, const HalfPlane& j, const HalfPlane& k, double& bound) noexcept {
  const double jk_l = j.ax * k.ay, jk_r = j.ay * k.ax;
  const double ik_l = i.ax * k.ay, ik_r = i.ay * k.ax;
  const double ij_l = i.ax * j.ay, ij_r = i.ay * j.ax;
  const double det = i.b * (jk_l - jk_r) - j.b * (ik_l - ik_r) + k.b * (ij_l - ij_r);
  const double perm = std::fabs(i.b) * (std::fabs(jk_l) + std::fabs(jk_r)) +
                      std::fabs(j.b) * (std::fabs(ik_l) + std::fabs(ik_r)) +
                      std::fabs(k.b) * (std::fabs(ij_l) + std::fabs(ij_r));
  bound = 6.0 * kEps * perm;
  return det;
}

/// Exact sign of the 3x3 determinant (no filter): the reference for the filtered versions.
inline int det3_sign_exact(const HalfPlane& i, const HalfPlane& j, const HalfPlane& k) noexcept {
  const Expansion<4> djk = exact_cross(j.ax, k.ay, j.ay, k.ax);
  const Expansion<4> dik = exact_cross(i.ax, k.ay, i.ay, k.ax);
  const Expansion<4> dij = exact_cross(i.ax, j.ay, i.ay, j.ax);
  Expansion<8> t1, t2, t3;
  scale(djk, i.b, t1);
  scale(dik, -j.b, t2);
  scale(dij, k.b, t3);
  Expansion<16> s;
  add(t1, t2, s);
  Expansion<24> all;
  add(s, t3, all);
  return all.sign();
}

/// Filtered exact sign of the 3x3 determinant.
inline int det3_sign(const HalfPlane& i, const HalfPlane& j, const HalfPlane& k) noexcept {
  double bound;
  const double det = det3_value(i, j, k, bound);
  if (det > bound) return 1;
  if (-det > bound) return -1;
  return det3_sign_exact(i, j, k);
}

/// Where the vertex v = line_i ∩ line_j lies relative to half-plane k:
/// +1 strictly inside (a_k . v < b_k), 0 on line k, -1 strictly outside.
/// Requires lines i and j not parallel (det2 of their normals != 0).
// Solving the 2x2 system shows a_k . v - b_k = -det3(i,j,k) / D(i,j), hence the product of signs.
inline int side(const HalfPlane& i, const HalfPlane& j, const HalfPlane& k) noexcept {
  return det3_sign(i, j, k) * det2_sign(i.ax, i.ay, j.ax, j.ay);
}

/// `side` with exact zeros resolved by symbolic perturbation (Simulation of Simplicity): every
/// offset b_m is replaced by b_m - eps^(1 / (1 + priority_m)) for an infinitesimal eps, i.e. each
/// line is pushed slightly inwards, the line with the largest priority the most. Never returns 0,
/// and the answers of all calls are those of one consistent generic configuration.
/// Priorities must be distinct (the clipper uses the half-plane's index in processing order).
// det is linear in each b with cofactors C_i = D(j,k), C_j = -D(i,k), C_k = D(i,j). The
// perturbation adds -eps_m C_m; the largest-priority term with C_m != 0 decides. C_k = D(i,j) != 0
// by the precondition, so a decision always exists.
inline int side_sos(const HalfPlane& i, const HalfPlane& j, const HalfPlane& k,
                    std::uint32_t prio_i, std::uint32_t prio_j, std::uint32_t prio_k) noexcept {
  const int dij = det2_sign(i.ax, i.ay, j.ax, j.ay);
  const int s = det3_sign(i, j, k);
  if (s != 0) return s * dij;
  struct Term { std::uint32_t prio; int cof; };
  Term t[3] = {{prio_i, det2_sign(j.ax, j.ay, k.ax, k.ay)},
               {prio_j, -det2_sign(i.ax, i.ay, k.ax, k.ay)},
               {prio_k, dij}};
  // Insertion order by decreasing priority (three elements).
  for (int a = 0; a < 3; ++a)
    for (int b = a + 1; b < 3; ++b)
      if (t[b].prio > t[a].prio) { const Term tmp = t[a]; t[a] = t[b]; t[b] = tmp; }
  for (const Term& term : t)
    if (term.cof != 0) return -term.cof * dij;
  return -dij * dij;  // unreachable: C_k = D(i,j) != 0
}

}  // namespace lfsrecon::detail
