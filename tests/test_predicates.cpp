// Tests of the exact predicates in lfs/predicates.hpp against independent exact oracles:
// __int128 arithmetic on integer-grid inputs (including many exactly degenerate configurations)
// and a small big-integer evaluation of the same polynomials on arbitrary doubles, used for
// near-degenerate inputs perturbed by a few ulps (relative 1e-16 .. 1e-15).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "lfsrecon/lfs/predicates.hpp"

namespace {

using lfsrecon::detail::HalfPlane;
__extension__ typedef __int128 i128;  // GCC extension; -Wpedantic needs the marker

int sign128(i128 v) { return (v > 0) - (v < 0); }

i128 det3_int(const HalfPlane& i, const HalfPlane& j, const HalfPlane& k) {
  auto I = [](double v) { return static_cast<i128>(static_cast<long long>(v)); };
  const i128 djk = I(j.ax) * I(k.ay) - I(j.ay) * I(k.ax);
  const i128 dik = I(i.ax) * I(k.ay) - I(i.ay) * I(k.ax);
  const i128 dij = I(i.ax) * I(j.ay) - I(i.ay) * I(j.ax);
  return I(i.b) * djk - I(j.b) * dik + I(k.b) * dij;
}

// ---- a minimal signed big integer: enough for exact sums of products of doubles ----
struct Big {
  bool neg = false;
  std::vector<std::uint32_t> mag;  // little-endian limbs, no leading zeros

  static Big from_i64(long long v) {
    Big r;
    r.neg = v < 0;
    unsigned long long m = v < 0 ? 0ULL - static_cast<unsigned long long>(v) : static_cast<unsigned long long>(v);
    while (m) {
      r.mag.push_back(static_cast<std::uint32_t>(m & 0xffffffffULL));
      m >>= 32;
    }
    return r;
  }
  void trim() {
    while (!mag.empty() && mag.back() == 0) mag.pop_back();
    if (mag.empty()) neg = false;
  }
  [[nodiscard]] int sign() const { return mag.empty() ? 0 : (neg ? -1 : 1); }
};

int cmp_mag(const Big& a, const Big& b) {
  if (a.mag.size() != b.mag.size()) return a.mag.size() < b.mag.size() ? -1 : 1;
  for (std::size_t i = a.mag.size(); i-- > 0;)
    if (a.mag[i] != b.mag[i]) return a.mag[i] < b.mag[i] ? -1 : 1;
  return 0;
}

Big mul(const Big& a, const Big& b) {
  Big r;
  if (a.mag.empty() || b.mag.empty()) return r;
  r.mag.assign(a.mag.size() + b.mag.size(), 0);
  for (std::size_t i = 0; i < a.mag.size(); ++i) {
    std::uint64_t carry = 0;
    for (std::size_t j = 0; j < b.mag.size(); ++j) {
      const std::uint64_t cur = r.mag[i + j] + static_cast<std::uint64_t>(a.mag[i]) * b.mag[j] + carry;
      r.mag[i + j] = static_cast<std::uint32_t>(cur);
      carry = cur >> 32;
    }
    std::size_t p = i + b.mag.size();
    while (carry) {
      const std::uint64_t cur = r.mag[p] + carry;
      r.mag[p++] = static_cast<std::uint32_t>(cur);
      carry = cur >> 32;
    }
  }
  r.neg = a.neg != b.neg;
  r.trim();
  return r;
}

Big shl(const Big& a, int bits) {
  Big r;
  r.neg = a.neg;
  const int limbs = bits / 32, rem = bits % 32;
  r.mag.assign(a.mag.size() + limbs + 1, 0);
  for (std::size_t i = 0; i < a.mag.size(); ++i) {
    const std::uint64_t v = static_cast<std::uint64_t>(a.mag[i]) << rem;
    r.mag[i + limbs] |= static_cast<std::uint32_t>(v);
    r.mag[i + limbs + 1] |= static_cast<std::uint32_t>(v >> 32);
  }
  r.trim();
  return r;
}

Big add_mag(const Big& a, const Big& b) {  // |a| + |b|, sign of a
  Big r;
  r.neg = a.neg;
  std::uint64_t carry = 0;
  for (std::size_t i = 0; i < std::max(a.mag.size(), b.mag.size()) || carry; ++i) {
    const std::uint64_t cur = carry + (i < a.mag.size() ? a.mag[i] : 0) + (i < b.mag.size() ? b.mag[i] : 0);
    r.mag.push_back(static_cast<std::uint32_t>(cur));
    carry = cur >> 32;
  }
  r.trim();
  return r;
}

Big sub_mag(const Big& a, const Big& b) {  // |a| - |b| with |a| >= |b|, sign of a
  Big r;
  r.neg = a.neg;
  std::int64_t borrow = 0;
  for (std::size_t i = 0; i < a.mag.size(); ++i) {
    std::int64_t cur = static_cast<std::int64_t>(a.mag[i]) - borrow - (i < b.mag.size() ? b.mag[i] : 0);
    borrow = cur < 0;
    if (cur < 0) cur += (1LL << 32);
    r.mag.push_back(static_cast<std::uint32_t>(cur));
  }
  r.trim();
  return r;
}

Big add(const Big& a, const Big& b) {
  if (a.neg == b.neg) return add_mag(a, b);
  return cmp_mag(a, b) >= 0 ? sub_mag(a, b) : sub_mag(b, a);
}

Big negate(Big a) {
  if (!a.mag.empty()) a.neg = !a.neg;
  return a;
}

// A double as mantissa * 2^exponent with an integer mantissa.
struct Dyadic {
  long long m;
  int e;
};
Dyadic dyadic(double v) {
  int e = 0;
  const double f = std::frexp(v, &e);  // v = f * 2^e, 0.5 <= |f| < 1
  return {static_cast<long long>(std::ldexp(f, 53)), e - 53};
}

// Exact sign of sum_t coef_t * x_t1 * x_t2 * x_t3 for products of doubles (coef = +-1).
struct Term3 {
  int coef;
  double x, y, z;
};
int exact_sign_of_sum(const std::vector<Term3>& terms) {
  int emin = 1 << 30;
  std::vector<std::pair<Big, int>> vals;
  for (const Term3& t : terms) {
    const Dyadic a = dyadic(t.x), b = dyadic(t.y), c = dyadic(t.z);
    Big p = mul(mul(Big::from_i64(a.m), Big::from_i64(b.m)), Big::from_i64(c.m));
    if (t.coef < 0) p = negate(p);
    const int e = a.e + b.e + c.e;
    emin = std::min(emin, e);
    vals.emplace_back(p, e);
  }
  Big sum;
  for (auto& [p, e] : vals) sum = add(sum, shl(p, e - emin));
  return sum.sign();
}

int oracle_det3(const HalfPlane& i, const HalfPlane& j, const HalfPlane& k) {
  return exact_sign_of_sum({{1, i.b, j.ax, k.ay}, {-1, i.b, j.ay, k.ax},
                            {-1, j.b, i.ax, k.ay}, {1, j.b, i.ay, k.ax},
                            {1, k.b, i.ax, j.ay}, {-1, k.b, i.ay, j.ax}});
}

int oracle_orient2d(double ax, double ay, double bx, double by, double cx, double cy) {
  return exact_sign_of_sum({{1, ax, by, 1.0}, {-1, ay, bx, 1.0}, {1, bx, cy, 1.0},
                            {-1, by, cx, 1.0}, {1, cx, ay, 1.0}, {-1, cy, ax, 1.0}});
}

TEST(Predicates, ExpansionPrimitivesAreErrorFree) {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int t = 0; t < 10000; ++t) {
    const double a = std::ldexp(u(rng), static_cast<int>(rng() % 80) - 40);
    const double b = std::ldexp(u(rng), static_cast<int>(rng() % 80) - 40);
    double x, y;
    lfsrecon::detail::two_product(a, b, x, y);
    // x + y - a*b == 0 exactly: check with the big-integer oracle.
    EXPECT_EQ(exact_sign_of_sum({{1, x, 1.0, 1.0}, {1, y, 1.0, 1.0}, {-1, a, b, 1.0}}), 0);
    lfsrecon::detail::two_sum(a, b, x, y);
    EXPECT_EQ(exact_sign_of_sum({{1, x, 1.0, 1.0}, {1, y, 1.0, 1.0}, {-1, a, 1.0, 1.0}, {-1, b, 1.0, 1.0}}), 0);
  }
}

TEST(Predicates, Det3MatchesInt128OnIntegerGrid) {
  std::mt19937_64 rng(42);
  std::uniform_int_distribution<long long> c(-(1LL << 20), 1LL << 20);
  std::uniform_int_distribution<long long> small(-3, 3);
  int zeros = 0;
  for (int t = 0; t < 200000; ++t) {
    HalfPlane i{double(c(rng)), double(c(rng)), double(c(rng))};
    HalfPlane j{double(c(rng)), double(c(rng)), double(c(rng))};
    HalfPlane k{double(c(rng)), double(c(rng)), double(c(rng))};
    if (t % 2 == 1) {
      // Exactly degenerate: row k = alpha * row i + beta * row j (three concurrent lines).
      const double al = double(small(rng)), be = double(small(rng));
      k = {al * i.ax + be * j.ax, al * i.ay + be * j.ay, al * i.b + be * j.b};
      if (t % 4 == 3) k.b += double(small(rng));  // off by at most 3 grid units: near-degenerate
    }
    const int expect = sign128(det3_int(i, j, k));
    zeros += expect == 0;
    ASSERT_EQ(lfsrecon::detail::det3_sign(i, j, k), expect) << t;
    ASSERT_EQ(lfsrecon::detail::det3_sign_exact(i, j, k), expect) << t;
    const i128 dij = static_cast<i128>(i.ax) * static_cast<i128>(j.ay) - static_cast<i128>(i.ay) * static_cast<i128>(j.ax);
    ASSERT_EQ(lfsrecon::detail::det2_sign(i.ax, i.ay, j.ax, j.ay), sign128(dij));
    if (dij != 0) {
      ASSERT_EQ(lfsrecon::detail::side(i, j, k), expect * sign128(dij));
    }
  }
  EXPECT_GT(zeros, 40000);  // the degenerate half really exercised exact zeros
}

TEST(Predicates, Orient2dMatchesInt128OnIntegerGrid) {
  std::mt19937_64 rng(7);
  std::uniform_int_distribution<long long> c(-(1LL << 26), 1LL << 26);
  std::uniform_int_distribution<long long> tt(-4, 4);
  int zeros = 0;
  for (int t = 0; t < 200000; ++t) {
    const long long ax = c(rng), ay = c(rng), bx = c(rng), by = c(rng);
    long long cx = c(rng), cy = c(rng);
    if (t % 2 == 1) {  // collinear: c = a + s (b - a)
      const long long s = tt(rng);
      cx = ax + s * (bx - ax);
      cy = ay + s * (by - ay);
      if (t % 4 == 3) cx += tt(rng);
    }
    const i128 det = static_cast<i128>(ax - cx) * (by - cy) - static_cast<i128>(ay - cy) * (bx - cx);
    zeros += det == 0;
    ASSERT_EQ(lfsrecon::detail::orient2d(double(ax), double(ay), double(bx), double(by), double(cx), double(cy)),
              sign128(det));
  }
  EXPECT_GT(zeros, 40000);
}

// Near-degenerate doubles: three concurrent lines with irrational-looking coefficients, then
// single coefficients moved by 0..8 ulps (relative 1e-16 .. 1e-15). The filter must hand these to
// the exact path and agree with the big-integer oracle.
TEST(Predicates, Det3NearDegenerateMatchesBigIntegerOracle) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::uniform_int_distribution<int> ulps(-8, 8);
  int nonzero = 0, filtered_out = 0;
  for (int t = 0; t < 20000; ++t) {
    const double px = u(rng), py = u(rng);  // the common point
    auto line_through = [&](double ang) {
      HalfPlane h{std::cos(ang), std::sin(ang), 0};
      h.b = h.ax * px + h.ay * py;
      return h;
    };
    const double scale = std::ldexp(1.0, static_cast<int>(rng() % 40) - 20);
    HalfPlane i = line_through(u(rng) * 3.2), j = line_through(u(rng) * 3.2), k = line_through(u(rng) * 3.2);
    for (HalfPlane* h : {&i, &j, &k}) {
      h->ax *= scale;
      h->ay *= scale;
      h->b *= scale;
    }
    double* coeffs[9] = {&i.ax, &i.ay, &i.b, &j.ax, &j.ay, &j.b, &k.ax, &k.ay, &k.b};
    double* target = coeffs[rng() % 9];
    const int steps = ulps(rng);
    for (int s = 0; s < std::abs(steps); ++s) *target = std::nextafter(*target, steps > 0 ? 1e300 : -1e300);
    const int expect = oracle_det3(i, j, k);
    nonzero += expect != 0;
    double bound;
    const double v = lfsrecon::detail::det3_value(i, j, k, bound);
    filtered_out += std::fabs(v) <= bound;
    ASSERT_EQ(lfsrecon::detail::det3_sign(i, j, k), expect) << t;
    ASSERT_EQ(lfsrecon::detail::det3_sign_exact(i, j, k), expect) << t;
  }
  EXPECT_GT(nonzero, 15000);
  EXPECT_GT(filtered_out, 15000);  // these really were decided by the exact path
}

TEST(Predicates, Orient2dNearDegenerateMatchesBigIntegerOracle) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::uniform_int_distribution<int> ulps(-8, 8);
  for (int t = 0; t < 20000; ++t) {
    const double ax = u(rng) * 1e3, ay = u(rng) * 1e3;
    const double dx = u(rng), dy = u(rng), s = u(rng) * 5;
    double cx = ax + s * dx, cy = ay + s * dy;  // nearly on the line a + t d (rounding)
    const int steps = ulps(rng);
    for (int q = 0; q < std::abs(steps); ++q) cx = std::nextafter(cx, steps > 0 ? 1e300 : -1e300);
    const double bx = ax + dx, by = ay + dy;
    ASSERT_EQ(lfsrecon::detail::orient2d(ax, ay, bx, by, cx, cy), oracle_orient2d(ax, ay, bx, by, cx, cy)) << t;
  }
}

// Symbolic perturbation: never zero, independent of the order of the two vertex lines, and equal
// to the sign for an explicit, suitably scaled inward perturbation of the offsets.
TEST(Predicates, SideSosIsAConsistentPerturbation) {
  std::mt19937_64 rng(11);
  std::uniform_int_distribution<long long> c(-6, 6);
  int degenerate = 0;
  for (int t = 0; t < 100000; ++t) {
    HalfPlane h[3];
    for (HalfPlane& x : h) x = {double(c(rng)), double(c(rng)), double(c(rng))};
    const std::uint32_t prio[3] = {static_cast<std::uint32_t>(rng() % 100), 0, 0};
    const std::uint32_t p1 = prio[0] + 1 + static_cast<std::uint32_t>(rng() % 5);
    const std::uint32_t p2 = p1 + 1 + static_cast<std::uint32_t>(rng() % 5);
    std::uint32_t pr[3] = {prio[0], p1, p2};
    std::shuffle(pr, pr + 3, rng);
    const double dij = h[0].ax * h[1].ay - h[0].ay * h[1].ax;
    if (dij == 0) continue;
    const int s = lfsrecon::detail::side_sos(h[0], h[1], h[2], pr[0], pr[1], pr[2]);
    ASSERT_NE(s, 0);
    ASSERT_EQ(s, lfsrecon::detail::side_sos(h[1], h[0], h[2], pr[1], pr[0], pr[2]));
    const int plain = lfsrecon::detail::side(h[0], h[1], h[2]);
    if (plain != 0) {
      ASSERT_EQ(s, plain);
      continue;
    }
    ++degenerate;
    // Explicit perturbation: scale offsets by 2^90 and subtract 2^(30 * rank) (rank 0,1,2 by
    // priority), so each rank dominates the cofactor-weighted terms of all lower ranks.
    int rank[3];
    for (int a = 0; a < 3; ++a) rank[a] = (pr[a] > pr[(a + 1) % 3]) + (pr[a] > pr[(a + 2) % 3]);
    i128 b[3];
    for (int a = 0; a < 3; ++a)
      b[a] = (static_cast<i128>(static_cast<long long>(h[a].b)) << 90) - (static_cast<i128>(1) << (30 * rank[a]));
    auto I = [](double v) { return static_cast<i128>(static_cast<long long>(v)); };
    const i128 d12 = I(h[1].ax) * I(h[2].ay) - I(h[1].ay) * I(h[2].ax);
    const i128 d02 = I(h[0].ax) * I(h[2].ay) - I(h[0].ay) * I(h[2].ax);
    const i128 d01 = I(h[0].ax) * I(h[1].ay) - I(h[0].ay) * I(h[1].ax);
    const i128 det = b[0] * d12 - b[1] * d02 + b[2] * d01;
    ASSERT_EQ(s, sign128(det) * sign128(d01)) << t;
  }
  EXPECT_GT(degenerate, 1000);
}

}  // namespace
