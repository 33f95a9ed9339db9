// Tests of the exact restricted Voronoi cell (lfs/restricted_voronoi_cell.hpp): lattices with known
// cells (square lattice = four co-circular neighbours, hexagonal lattice), superset / equality
// against the cell from all points, monotonicity under clipping, the security-radius exit,
// exact convexity, and random near-degenerate perturbations.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "lfsrecon/lfs/restricted_voronoi_cell.hpp"

namespace {

using lfsrecon::RestrictedVoronoiCell;
using lfsrecon::detail::HalfPlane;

struct Offset {
  double x, y, z;
};

// Half-planes of 3D offsets in the plane z = 0 (s at the origin), sorted by 3D distance.
std::vector<HalfPlane> planes_of(std::vector<Offset> q) {
  std::stable_sort(q.begin(), q.end(), [](const Offset& a, const Offset& b) {
    return a.x * a.x + a.y * a.y + a.z * a.z < b.x * b.x + b.y * b.y + b.z * b.z;
  });
  std::vector<HalfPlane> h;
  for (const Offset& o : q) h.push_back({o.x, o.y, 0.5 * (o.x * o.x + o.y * o.y + o.z * o.z)});
  return h;
}

double box_for(const std::vector<HalfPlane>& h) { return 4.0 * std::sqrt(2.0 * h.back().b); }

// Exact validity: every vertex strictly inside every non-incident edge's half-plane (strictly
// convex, no duplicate vertex, no zero-length edge), D > 0 at every vertex, s strictly inside.
// With `distinct_coordinates`, also no two constructed vertices may coincide; only meaningful for
// exactly representable configurations (rounded co-circular input has exact, ~1e-17-long edges).
void expect_valid(const RestrictedVoronoiCell& c, bool distinct_coordinates = false) {
  const int m = c.size();
  ASSERT_GE(m, 3);
  for (int t = 0; t < m; ++t) {
    const HalfPlane& i = c.plane(c.edge_plane(t));
    const HalfPlane& j = c.plane(c.edge_plane((t + 1) % m));
    ASSERT_GT(i.b, 0.0);
    ASSERT_EQ(lfsrecon::detail::det2_sign(i.ax, i.ay, j.ax, j.ay), 1) << "vertex " << t;
    for (int e = 0; e < m; ++e) {
      if (e == t || e == (t + 1) % m) continue;
      ASSERT_EQ(lfsrecon::detail::side(i, j, c.plane(c.edge_plane(e))), 1) << "vertex " << t << " edge " << e;
    }
  }
  if (!distinct_coordinates) return;
  for (int t = 0; t < m; ++t)
    for (int u = t + 1; u < m; ++u)
      EXPECT_FALSE(c.vertex(t).x == c.vertex(u).x && c.vertex(t).y == c.vertex(u).y) << "duplicate vertex";
}

RestrictedVoronoiCell build(const std::vector<HalfPlane>& h, bool early_exit, lfsrecon::CellClipStats* st = nullptr) {
  RestrictedVoronoiCell c;
  c.reset(box_for(h));
  const lfsrecon::CellClipStats s = lfsrecon::clip_by_neighbours(c, h, early_exit);
  EXPECT_FALSE(s.invalid);
  if (st) *st = s;
  return c;
}

std::vector<Offset> square_lattice(double h, int r, double rot = 0) {
  std::vector<Offset> q;
  for (int i = -r; i <= r; ++i)
    for (int j = -r; j <= r; ++j) {
      if (i == 0 && j == 0) continue;
      const double x = i * h, y = j * h;
      q.push_back({std::cos(rot) * x - std::sin(rot) * y, std::sin(rot) * x + std::cos(rot) * y, 0});
    }
  return q;
}

std::vector<Offset> hex_lattice(double h, int r) {
  std::vector<Offset> q;
  for (int i = -r; i <= r; ++i)
    for (int j = -r; j <= r; ++j) {
      if (i == 0 && j == 0) continue;
      q.push_back({h * (i + 0.5 * j), h * (std::sqrt(3.0) / 2 * j), 0});
    }
  return q;
}

TEST(RestrictedVoronoiCell, SquareLatticeCoCircular) {
  // h = 1 and h = 0.25: the diagonal neighbours' bisectors pass exactly through the corners.
  for (double h : {1.0, 0.25, 8.0}) {
    const std::vector<HalfPlane> planes = planes_of(square_lattice(h, 3));
    for (bool exit : {true, false}) {
      const RestrictedVoronoiCell c = build(planes, exit);
      expect_valid(c, true);
      EXPECT_EQ(c.size(), 4);  // the exactly co-circular corners produce no extra (zero) edges
      EXPECT_FALSE(c.touches_box());
      EXPECT_NEAR(std::sqrt(c.max_radius2()), h / std::sqrt(2.0), 1e-15 * h);
    }
  }
  // Inexact spacing and a rotation: degeneracies are broken by rounding in unknown ways; the cell
  // must stay valid and φ is h/√2 to rounding.
  for (double rot : {0.0, 0.3, 1.1}) {
    const double h = 0.1;
    const RestrictedVoronoiCell c = build(planes_of(square_lattice(h, 3, rot)), true);
    expect_valid(c);
    EXPECT_NEAR(std::sqrt(c.max_radius2()), h / std::sqrt(2.0), 1e-13 * h);
  }
}

TEST(RestrictedVoronoiCell, HexagonalLattice) {
  for (double h : {1.0, 0.01, 37.5}) {
    const RestrictedVoronoiCell c = build(planes_of(hex_lattice(h, 4)), true);
    expect_valid(c, true);
    EXPECT_EQ(c.size(), 6);
    EXPECT_NEAR(std::sqrt(c.max_radius2()), h / std::sqrt(3.0), 1e-13 * h);
  }
}

// A ring of N neighbours at distance 2 (bisectors at distance 1) gives the regular N-gon, whose
// vertices lie at 1 / cos(pi / N). Cells of up to 64 vertices are clipped by the bit-mask path and
// larger ones by the general path, so N = 60 .. 96 crosses from one to the other while the polygon
// grows; in ring order and in a scattered order (a stride coprime to N), which cuts runs that wrap
// around the vertex array.
TEST(RestrictedVoronoiCell, RegularPolygonsAcrossTheMaskedAndGeneralClip) {
  constexpr double kPi = 3.14159265358979323846;
  for (const int n : {60, 64, 65, 80, 96}) {
    for (const int stride : {1, 7}) {
      std::vector<HalfPlane> h;
      for (int j = 0; j < n; ++j) {
        const double t = 2 * kPi * ((j * stride) % n) / n;
        h.push_back({2 * std::cos(t), 2 * std::sin(t), 2.0});
      }
      RestrictedVoronoiCell c;
      c.reset(8.0);
      const lfsrecon::CellClipStats st = lfsrecon::clip_by_neighbours(c, h, false);
      EXPECT_FALSE(st.invalid) << n << " stride " << stride;
      expect_valid(c);
      EXPECT_EQ(c.size(), n) << "stride " << stride;
      EXPECT_FALSE(c.touches_box());
      EXPECT_NEAR(std::sqrt(c.max_radius2()), 1.0 / std::cos(kPi / n), 1e-13) << n << " stride " << stride;
    }
  }
}

TEST(RestrictedVoronoiCell, ThreeDimensionalOffsetsEnlargeTheCell) {
  // Lifting the neighbours out of the plane moves each bisector outwards: the cell is
  // Vor(s) ∩ plane, so at height z the distance of the line becomes (h^2 + z^2) / (2h).
  const double h = 1, z = 0.3;
  std::vector<Offset> q = square_lattice(h, 2);
  for (Offset& o : q) o.z = z * (o.x * o.x + o.y * o.y) / (h * h);  // a paraboloid-like lift
  const RestrictedVoronoiCell c = build(planes_of(q), true);
  expect_valid(c);
  const double half = (h * h + z * z) / (2 * h);
  EXPECT_NEAR(std::sqrt(c.max_radius2()), half * std::sqrt(2.0), 1e-12);
}

// Random planar cloud: the cell from the k nearest is a superset of the cell from all points, and
// equal to it once k is large; clipping is monotone.
TEST(RestrictedVoronoiCell, KNeighbourCellIsSupersetAndConverges) {
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Offset> cloud;
  for (int i = 0; i < 3000; ++i) cloud.push_back({u(rng), u(rng), 0});
  int tested = 0;
  for (int probe = 0; probe < 200; ++probe) {
    // A cloud point near the centre becomes s; offsets relative to it.
    const Offset s = cloud[probe];
    if (std::fabs(s.x) > 0.6 || std::fabs(s.y) > 0.6) continue;
    std::vector<Offset> q;
    for (std::size_t i = 0; i < cloud.size(); ++i)
      if (i != static_cast<std::size_t>(probe)) q.push_back({cloud[i].x - s.x, cloud[i].y - s.y, 0});
    const std::vector<HalfPlane> all = planes_of(q);
    RestrictedVoronoiCell full;
    full.reset(4.0);
    lfsrecon::clip_by_neighbours(full, all, true);
    expect_valid(full);
    ++tested;
    double prev_phi2 = std::numeric_limits<double>::infinity();
    for (std::size_t k : {4u, 6u, 8u, 12u, 16u, 24u, 48u}) {
      const std::vector<HalfPlane> first(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(k));
      RestrictedVoronoiCell c;
      c.reset(4.0);
      lfsrecon::clip_by_neighbours(c, first, true);
      expect_valid(c);
      // Superset: every vertex of the full cell is inside every edge half-plane of the k-cell.
      for (int t = 0; t < full.size(); ++t)
        for (int e = 0; e < c.size(); ++e) {
          const HalfPlane& hp = c.plane(c.edge_plane(e));
          const int sd = lfsrecon::detail::side(full.plane(full.edge_plane(t)),
                                                full.plane(full.edge_plane((t + 1) % full.size())), hp);
          ASSERT_GE(sd, 0) << "k=" << k;
        }
      EXPECT_LE(full.max_radius2(), c.max_radius2() * (1 + 1e-14));
      EXPECT_LE(c.max_radius2(), prev_phi2 * (1 + 1e-14)) << "φ grew when neighbours were added";
      prev_phi2 = c.max_radius2();
      if (k == 48) {  // enough neighbours: the same polygon (same edge sequence, up to rotation)
        ASSERT_EQ(c.size(), full.size());
        int offset = -1;
        for (int t = 0; t < c.size(); ++t)
          if (c.plane(c.edge_plane(t)).b == full.plane(full.edge_plane(0)).b &&
              c.plane(c.edge_plane(t)).ax == full.plane(full.edge_plane(0)).ax)
            offset = t;
        ASSERT_GE(offset, 0);
        for (int t = 0; t < c.size(); ++t) {
          const HalfPlane& a = c.plane(c.edge_plane((t + offset) % c.size()));
          const HalfPlane& b = full.plane(full.edge_plane(t));
          EXPECT_TRUE(a.ax == b.ax && a.ay == b.ay && a.b == b.b);
        }
      }
    }
  }
  EXPECT_GT(tested, 50);
}

TEST(RestrictedVoronoiCell, ClippingOnlyShrinks) {
  std::mt19937_64 rng(4);
  std::normal_distribution<double> g(0.0, 1.0);
  for (int trial = 0; trial < 500; ++trial) {
    std::vector<Offset> q;
    for (int i = 0; i < 20; ++i) q.push_back({g(rng), g(rng), 0.2 * g(rng)});
    const std::vector<HalfPlane> h = planes_of(q);
    RestrictedVoronoiCell c;
    c.reset(box_for(h));
    double prev = c.max_radius2();
    for (const HalfPlane& p : h) {
      ASSERT_NE(c.clip(p), lfsrecon::ClipOutcome::invalid);
      EXPECT_LE(c.max_radius2(), prev * (1 + 1e-14));
      prev = c.max_radius2();
    }
    expect_valid(c);
  }
}

TEST(RestrictedVoronoiCell, EarlyExitGivesTheSamePolygon) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int certified = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    std::vector<Offset> q;
    const int n = 8 + trial % 40;
    for (int i = 0; i < n; ++i) q.push_back({u(rng), u(rng), 0.1 * u(rng)});
    const std::vector<HalfPlane> h = planes_of(q);
    lfsrecon::CellClipStats s_exit, s_all;
    const RestrictedVoronoiCell a = build(h, true, &s_exit);
    const RestrictedVoronoiCell b = build(h, false, &s_all);
    certified += s_exit.certified;
    if (s_exit.certified) {
      EXPECT_LT(s_exit.processed, n);
    }
    EXPECT_EQ(s_all.processed, n);
    ASSERT_EQ(a.size(), b.size());
    for (int t = 0; t < a.size(); ++t) {
      const HalfPlane& pa = a.plane(a.edge_plane(t));
      const HalfPlane& pb = b.plane(b.edge_plane(t));
      EXPECT_TRUE(pa.ax == pb.ax && pa.ay == pb.ay && pa.b == pb.b);
      EXPECT_EQ(a.vertex(t).x, b.vertex(t).x);
      EXPECT_EQ(a.vertex(t).y, b.vertex(t).y);
    }
  }
  EXPECT_GT(certified, 1000);  // the exit really fired in most trials
}

TEST(RestrictedVoronoiCell, UnboundedCellTouchesTheBox) {
  // Neighbours only on one side (a boundary sample): the cell reaches the start square.
  std::vector<Offset> q;
  for (int i = -3; i <= 3; ++i)
    for (int j = 0; j <= 3; ++j)
      if (i != 0 || j != 0) q.push_back({double(i), double(j), 0});
  lfsrecon::CellClipStats st;
  const RestrictedVoronoiCell c = build(planes_of(q), true, &st);
  expect_valid(c);
  EXPECT_TRUE(c.touches_box());
  EXPECT_FALSE(st.certified);
}

TEST(RestrictedVoronoiCell, NearDegeneratePerturbationsStayValid) {
  std::mt19937_64 rng(6);
  std::uniform_int_distribution<int> ulps(-6, 6);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 3000; ++trial) {
    const bool hex = trial % 2 == 1;
    std::vector<Offset> q = hex ? hex_lattice(1.0, 3) : square_lattice(1.0, 3);
    for (Offset& o : q) {
      if (trial % 3 == 0) {  // relative 1e-15 jitter
        o.x *= 1 + 1e-15 * u(rng);
        o.y *= 1 + 1e-15 * u(rng);
      } else {  // a few ulps
        for (double* c : {&o.x, &o.y}) {
          const int s = ulps(rng);
          for (int t = 0; t < std::abs(s); ++t) *c = std::nextafter(*c, s > 0 ? 1e300 : -1e300);
        }
      }
    }
    const RestrictedVoronoiCell c = build(planes_of(q), true);
    expect_valid(c);
    EXPECT_NEAR(std::sqrt(c.max_radius2()), hex ? 1 / std::sqrt(3.0) : 1 / std::sqrt(2.0), 1e-13);
  }
}

}  // namespace
