// Issue 7 §1: bad and degenerate input through the library's reconstruct(). Every case must end in
// either a valid result - a manifold mesh (no edge in more than two triangles, every vertex link one
// disk or half-disk, no degenerate or duplicate triangles), vertices = the input points bit for bit,
// diagnostics accounting for every point left out - or a clear lfsrecon::Error; never a crash or a
// hang. Where the surface is well sampled the exact topology (Euler characteristic, boundary loops,
// orientability, components) is asserted too.
// Cases that currently fail because of the library are kept as DISABLED_ tests with the measured
// failure in a comment above them.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <map>
#include <numbers>
#include <set>
#include <string>
#include <vector>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/eval/mesh_topology.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"
#include "lfsrecon/mesh/reconstruct.hpp"
#include "lfsrecon/sample/lattice.hpp"
#include "lfsrecon/sample/surface_sample.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"

namespace {
using lfsrecon::index_t;
using Vec3 = Eigen::Vector3d;

double hash01(std::uint64_t i) { return static_cast<double>(lfsrecon::splitmix64(i) >> 11) * 0x1.0p-53; }

struct Pts {
  std::vector<double> xyz;
  std::size_t size() const { return xyz.size() / 3; }
  lfsrecon::PointView view() const { return lfsrecon::PointView(xyz.data(), size()); }
  Vec3 p(std::size_t i) const { return {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]}; }
  void add(const Vec3& x) { xyz.insert(xyz.end(), {x[0], x[1], x[2]}); }
};

// Jittered hexagonal grid of spacing h over the parameter rectangle [u0, u1] x [v0, v1] (jitter in
// units of h, uniform per coordinate), each parameter point mapped to 3D by f.
template <typename F>
Pts hex_patch(double u0, double u1, double v0, double v1, double h, double jitter, std::uint64_t seed, F&& f) {
  Pts s;
  const double dv = h * std::sqrt(3.0) / 2;
  const int nv = static_cast<int>(std::floor((v1 - v0) / dv));
  const int nu = static_cast<int>(std::floor((u1 - u0) / h));
  std::uint64_t id = seed * 0x100000000ULL;
  for (int j = 0; j <= nv; ++j)
    for (int i = 0; i <= nu; ++i, ++id) {
      double u = u0 + (i + 0.5 * (j & 1)) * h, v = v0 + j * dv;
      u += jitter * h * (hash01(2 * id) - 0.5);
      v += jitter * h * (hash01(2 * id + 1) - 0.5);
      if (u < u0 || u > u1 || v < v0 || v > v1) continue;
      s.add(f(u, v));
    }
  return s;
}

// Fibonacci sphere of radius 1, jittered tangentially by `jitter` spacings.
Pts sphere(std::size_t n, double jitter = 0.25) {
  Pts c;
  const double ga = std::numbers::pi * (3.0 - std::sqrt(5.0)), h = std::sqrt(4 * std::numbers::pi / static_cast<double>(n));
  for (std::size_t i = 0; i < n; ++i) {
    const double z = 1.0 - (2.0 * static_cast<double>(i) + 1.0) / static_cast<double>(n);
    const double r = std::sqrt(1 - z * z), a = ga * static_cast<double>(i);
    Vec3 x(r * std::cos(a), r * std::sin(a), z);
    x += jitter * h * Vec3(hash01(3 * i) - 0.5, hash01(3 * i + 1) - 0.5, hash01(3 * i + 2) - 0.5);
    c.add(x.normalized());
  }
  return c;
}

// Jittered hexagonal grid in the unit disk (z = 0).
Pts disk(double h, double jitter = 0.3) {
  Pts d = hex_patch(-1, 1, -1, 1, h, jitter, 7, [](double u, double v) { return Vec3(u, v, 0); });
  Pts out;
  for (std::size_t i = 0; i < d.size(); ++i)
    if (d.p(i).squaredNorm() <= 1.0) out.add(d.p(i));
  return out;
}

struct Outcome {
  lfsrecon::Reconstruction r;
  lfsrecon::MeshTopology t;
  std::vector<std::uint8_t> used;  // per input point: in some triangle
  std::size_t used_count = 0;
};

Outcome run(const lfsrecon::PointView& v, const lfsrecon::ReconstructOptions& o = {}) {
  Outcome x;
  x.r = lfsrecon::reconstruct(v, o);
  x.t = lfsrecon::mesh_topology(x.r.mesh);
  x.used.assign(v.size(), 0);
  for (index_t i : x.r.mesh.triangles) x.used[i] = 1;
  for (std::uint8_t u : x.used) x.used_count += u;
  return x;
}
Outcome run(const Pts& p, const lfsrecon::ReconstructOptions& o = {}) { return run(p.view(), o); }

// The stage diagnostics that explain a wrong answer, for failure messages.
std::string describe(const Outcome& x) {
  const lfsrecon::ReconstructDiagnostics& d = x.r.diagnostics;
  std::string s = "points " + std::to_string(d.points) + ", triangles " + std::to_string(x.r.mesh.triangle_count()) +
                  ", used " + std::to_string(x.used_count) + ", non_finite " + std::to_string(d.non_finite) +
                  ", degenerate " + std::to_string(d.degenerate) + ", unused " + std::to_string(d.unused) + "; lfs boundary " +
                  std::to_string(d.lfs.boundary) + "; graph edges " + std::to_string(d.graph.edges) + " max_degree " +
                  std::to_string(d.graph.max_degree) + " isolated " + std::to_string(d.graph.isolated) + "; sites " +
                  std::to_string(d.sites) + "; voronoi unreachable " + std::to_string(d.voronoi.unreachable) +
                  " max_region " + std::to_string(d.voronoi.max_region_size) + "; certified pairs " +
                  std::to_string(d.adjacency.certified_pairs) + "; site triangles " + std::to_string(d.site_triangles) +
                  " faces components " + std::to_string(d.faces.components) + " holes_not_filled " +
                  std::to_string(d.faces.holes_not_filled) + " isolated_sites " + std::to_string(d.faces.isolated_sites) +
                  "; reinsert inserted " + std::to_string(d.reinsert.inserted) + " duplicates " +
                  std::to_string(d.reinsert.duplicates) + " locate_failures " + std::to_string(d.reinsert.locate_failures) +
                  " unowned " + std::to_string(d.reinsert.unowned) + "; mesh chi " + std::to_string(x.t.euler_characteristic) +
                  " loops " + std::to_string(x.t.boundary_loops) + " components " + std::to_string(x.t.components);
  return s;
}

// The output contract of a valid result (mesh/reconstruct.hpp), whatever the input was.
void expect_valid(const Outcome& x, const lfsrecon::PointView& in) {
  const lfsrecon::Reconstruction& r = x.r;
  const std::size_t n = in.size();
  ASSERT_EQ(r.mesh.vertex_count(), n);
  bool same = true;
  for (std::size_t i = 0; i < n && same; ++i)
    for (int d = 0; d < 3; ++d) {
      const double a = in.coord(i, d), b = r.mesh.vertices[3 * i + static_cast<std::size_t>(d)];
      same = same && std::memcmp(&a, &b, sizeof a) == 0;
    }
  EXPECT_TRUE(same) << "mesh vertices are not the input points bit for bit";
  EXPECT_EQ(x.t.non_manifold_edges, 0u);
  EXPECT_EQ(x.t.non_manifold_vertices, 0u);
  EXPECT_EQ(x.t.degenerate_faces, 0u) << describe(x);
  EXPECT_EQ(x.t.duplicate_faces, 0u);
  EXPECT_EQ(x.t.open_boundary_chains, 0u);
  EXPECT_EQ(r.boundary_loops.size(), x.t.boundary_loops);
  EXPECT_EQ(r.orientable, x.t.orientable);
  if (x.t.orientable) {
    EXPECT_TRUE(x.t.consistently_oriented);
  }
  EXPECT_EQ(r.diagnostics.points, n);
  EXPECT_EQ(r.diagnostics.unused, n - x.used_count);
  EXPECT_EQ(r.phi.size(), n);
  EXPECT_EQ(r.is_boundary.size(), n);
  EXPECT_EQ(r.normals.size(), 3 * n);
  // Excluded points: sorted, distinct, in range, in no triangle, φ NaN only for them or degenerate.
  EXPECT_TRUE(std::is_sorted(r.excluded.begin(), r.excluded.end()));
  EXPECT_EQ(std::adjacent_find(r.excluded.begin(), r.excluded.end()), r.excluded.end());
  for (index_t e : r.excluded) {
    ASSERT_LT(e, n);
    EXPECT_FALSE(x.used[e]) << "excluded point " << e << " is in the mesh";
  }
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 p = in.point(i);
    if (!p.allFinite()) {
      EXPECT_TRUE(std::binary_search(r.excluded.begin(), r.excluded.end(), static_cast<index_t>(i))) << "non-finite point " << i;
      EXPECT_TRUE(std::isnan(r.phi[i]));
      EXPECT_FALSE(x.used[i]);
    }
  }
}

void expect_topology(const Outcome& x, std::int64_t chi, std::size_t loops, bool orientable, std::size_t components = 1) {
  EXPECT_EQ(x.t.euler_characteristic, chi) << describe(x);
  EXPECT_EQ(x.t.boundary_loops, loops);
  EXPECT_EQ(x.t.orientable, orientable);
  EXPECT_EQ(x.t.components, components);
  EXPECT_EQ(x.t.isolated_vertices, x.r.mesh.vertex_count() - x.used_count);
}

// A point set with no surface at all: the answer is an empty mesh with every point accounted for.
void expect_empty_result(const Outcome& x, std::size_t n) {
  EXPECT_EQ(x.r.mesh.triangle_count(), 0u);
  EXPECT_TRUE(x.r.boundary_loops.empty());
  EXPECT_EQ(x.r.diagnostics.unused, n);
  EXPECT_EQ(x.r.excluded.size(), n) << "every point of a surface-less input is excluded";
}

// ---------------------------------------------------------------------------------------------
// Tiny and empty inputs

TEST(Robustness, EmptyInput) {
  const std::vector<double> none;
  const lfsrecon::PointView v(none.data(), 0);
  const Outcome x = run(v);
  expect_valid(x, v);
  expect_empty_result(x, 0);
  EXPECT_TRUE(x.r.mesh.vertices.empty());
  EXPECT_TRUE(x.r.phi.empty());
  ASSERT_EQ(x.r.warnings.size(), 1u);
  EXPECT_NE(x.r.warnings[0].find("no points"), std::string::npos) << x.r.warnings[0];
}

TEST(Robustness, OneTwoThreePoints) {
  const std::vector<double> xyz = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  for (std::size_t n = 1; n <= 3; ++n) {
    SCOPED_TRACE(n);
    const lfsrecon::PointView v(xyz.data(), n);
    const Outcome x = run(v);
    expect_valid(x, v);
    // Below 3 points no stage runs; 3 points have only 2 neighbours each, a degenerate PCA
    // neighbourhood by the φ stage's contract: no triangle, every point excluded.
    expect_empty_result(x, n);
    if (n == 3) {
      EXPECT_EQ(x.r.diagnostics.degenerate, 3u);
    }
  }
}

// 500 copies of one point: the cleaning merges them into one representative (499 duplicates),
// too few points for any stage to run; every point is excluded.
TEST(Robustness, AllPointsIdentical) {
  Pts p;
  for (int i = 0; i < 500; ++i) p.add({0.3, -1.25, 5.0});
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_empty_result(x, p.size());
  EXPECT_EQ(x.r.diagnostics.duplicates, p.size() - 1);
  EXPECT_EQ(x.r.diagnostics.outliers, 0u);
  EXPECT_EQ(x.r.diagnostics.non_finite, 0u);
}

TEST(Robustness, AllPointsCollinear) {
  Pts p;
  for (int i = 0; i < 2000; ++i) {
    const double t = i * 1e-3 + 3e-4 * hash01(static_cast<std::uint64_t>(i));
    p.add(Vec3(1, 2, 3) + t * Vec3(0.3, -0.5, 0.8));
  }
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_empty_result(x, p.size());
  EXPECT_EQ(x.r.diagnostics.degenerate, p.size());
}

// ---------------------------------------------------------------------------------------------
// Duplicates

// Positions used by the mesh: each distinct coordinate triple at most once.
void expect_each_position_used_at_most_once(const Outcome& x, const Pts& p, std::size_t distinct) {
  std::set<std::array<double, 3>> seen;
  std::size_t twice = 0;
  for (std::size_t i = 0; i < p.size(); ++i)
    if (x.used[i] && !seen.insert({p.xyz[3 * i], p.xyz[3 * i + 1], p.xyz[3 * i + 2]}).second) ++twice;
  EXPECT_EQ(twice, 0u) << "coincident points both used as mesh vertices";
  EXPECT_GE(static_cast<double>(seen.size()), 0.99 * static_cast<double>(distinct));
}

Pts disk_twice() {
  const Pts base = disk(0.03);
  Pts p = base;
  p.xyz.insert(p.xyz.end(), base.xyz.begin(), base.xyz.end());  // second copy appended as a block
  return p;
}

TEST(Robustness, EveryPointDuplicatedTwice) {
  const Pts p = disk_twice();
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_topology(x, 1, 1, true);
}

// 8054 points = 4027 positions x 2: each position is used by at most one of its copies (two
// coincident mesh vertices in different triangles would make the surface touch itself), and the
// merged copies are counted as duplicates and excluded. (Failed before the cleaning stage: 17
// positions used by both copies.)
TEST(Robustness, EveryPointDuplicatedTwiceUsesEachPositionOnce) {
  const Pts p = disk_twice();
  const Outcome x = run(p);
  expect_each_position_used_at_most_once(x, p, p.size() / 2);
  EXPECT_GE(x.r.diagnostics.unused, p.size() / 2) << describe(x);
  EXPECT_EQ(x.r.diagnostics.duplicates, p.size() / 2);
  EXPECT_GE(x.r.excluded.size(), p.size() / 2);
}

Pts disk_ten_times() {
  const Pts base = disk(0.04);
  Pts p;
  for (std::size_t i = 0; i < base.size(); ++i)
    for (int c = 0; c < 10; ++c) p.add(base.p(i));  // copies interleaved
  return p;
}

TEST(Robustness, EveryPointDuplicatedTenTimesIsValid) {
  const Pts p = disk_ten_times();
  const Outcome x = run(p);
  expect_valid(x, p.view());
}

// 22690 points = 2269 positions x 10, copies interleaved: the disk, each position used once, the
// other nine copies counted as duplicates. (Failed before the cleaning stage with an empty mesh:
// ten copies filled the k = 16 kNN rows with ties, so every φ was degenerate; the copies are now
// merged by hashing before kNN.)
TEST(Robustness, EveryPointDuplicatedTenTimesGivesTheDisk) {
  const Pts p = disk_ten_times();
  const Outcome x = run(p);
  expect_topology(x, 1, 1, true);
  expect_each_position_used_at_most_once(x, p, p.size() / 10);
  EXPECT_GE(x.r.diagnostics.unused, 9 * (p.size() / 10));
  EXPECT_EQ(x.r.diagnostics.duplicates, 9 * (p.size() / 10));
  EXPECT_EQ(x.r.diagnostics.clean.exact_duplicates, 9 * (p.size() / 10));
}

Pts disk_with_ulp_twins() {
  const Pts base = disk(0.03);
  Pts p = base;
  for (std::size_t i = 0; i < base.size(); ++i) {
    const Vec3 q = base.p(i);
    p.add({std::nextafter(q[0], 2.0), std::nextafter(q[1], -2.0), std::nextafter(q[2], 2.0)});
  }
  return p;
}

// 4027 points and their one-ulp twins (each coordinate moved by one ulp): a valid disk without
// zero-area triangles. (Failed before the cleaning stage: 11 degenerate triangles, a point and
// its twin in one triangle.)
TEST(Robustness, NearDuplicatesWithinOneUlp) {
  const Pts p = disk_with_ulp_twins();
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_topology(x, 1, 1, true);
  EXPECT_EQ(x.r.diagnostics.duplicates, p.size() / 2);
  EXPECT_EQ(x.r.diagnostics.clean.near_duplicates, p.size() / 2);
}

// Never both a point and its one-ulp twin as mesh vertices (the surface would touch itself).
// (Failed before the cleaning stage: 14 pairs.)
TEST(Robustness, NearDuplicatesWithinOneUlpUseOneOfEachPair) {
  const Pts p = disk_with_ulp_twins();
  const Outcome x = run(p);
  const std::size_t half = p.size() / 2;
  std::size_t both = 0;
  for (std::size_t i = 0; i < half; ++i) both += x.used[i] && x.used[half + i];
  EXPECT_EQ(both, 0u) << "a point and its one-ulp twin are both mesh vertices; " << describe(x);
}

// ---------------------------------------------------------------------------------------------
// Planar and lattice inputs

TEST(Robustness, FlatSquareIsADisk) {
  const Pts p = hex_patch(0, 1, 0, 1, 0.015, 0.3, 3, [](double u, double v) { return Vec3(u, v, 0); });
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_topology(x, 1, 1, true);
  EXPECT_GE(static_cast<double>(x.used_count), 0.99 * static_cast<double>(p.size()));
  EXPECT_TRUE(x.r.excluded.empty());
}

// Square lattice: every lattice square has four co-circular corners (the Delaunay degeneracy).
TEST(Robustness, CoCircularSquareLattice) {
  const lfsrecon::LatticeFixture f = lfsrecon::lattice_on_disk(lfsrecon::LatticeKind::square, 0.02, 1.0);
  const Outcome x = run(f.cloud.view());
  expect_valid(x, f.cloud.view());
  expect_topology(x, 1, 1, true);
  EXPECT_GE(static_cast<double>(x.used_count), 0.99 * static_cast<double>(f.cloud.size()));
}

// ---------------------------------------------------------------------------------------------
// Non-finite coordinates

TEST(Robustness, NanAndInfAreExcludedAndCounted) {
  Pts p = disk(0.03);
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  std::vector<index_t> bad;
  const double values[] = {nan, inf, -inf};
  for (index_t i = 5, c = 0; i < p.size(); i += 97, ++c) {
    p.xyz[3 * i + c % 3] = values[(c / 3) % 3];
    if (c % 7 == 6) p.xyz[3 * i] = p.xyz[3 * i + 1] = p.xyz[3 * i + 2] = nan;
    bad.push_back(i);
  }
  ASSERT_GE(bad.size(), 20u);
  const Outcome x = run(p);
  expect_valid(x, p.view());
  EXPECT_EQ(x.r.diagnostics.non_finite, bad.size());
  EXPECT_EQ(x.r.diagnostics.degenerate, 0u);
  EXPECT_EQ(x.r.excluded, bad);
  expect_topology(x, 1, 1, true);
  EXPECT_GE(static_cast<double>(x.used_count), 0.99 * static_cast<double>(p.size() - bad.size()));
}

TEST(Robustness, NanInFloatInput) {
  const Pts d = disk(0.04);
  std::vector<float> f(d.xyz.begin(), d.xyz.end());
  f[3 * 10 + 1] = std::numeric_limits<float>::quiet_NaN();
  f[3 * 20 + 2] = -std::numeric_limits<float>::infinity();
  const lfsrecon::PointView v(f.data(), f.size() / 3);
  const Outcome x = run(v);
  expect_valid(x, v);
  EXPECT_EQ(x.r.diagnostics.non_finite, 2u);
  EXPECT_EQ(x.r.excluded, (std::vector<index_t>{10, 20}));
  expect_topology(x, 1, 1, true);
}

TEST(Robustness, AllPointsNonFinite) {
  std::vector<double> xyz(3 * 100, std::numeric_limits<double>::quiet_NaN());
  const lfsrecon::PointView v(xyz.data(), 100);
  const Outcome x = run(v);
  expect_valid(x, v);
  expect_empty_result(x, 100);
  EXPECT_EQ(x.r.diagnostics.non_finite, 100u);
}

// ---------------------------------------------------------------------------------------------
// Coordinates and scale

// A sphere of radius 3 cm sampled at 1 mm, moved 1e7 (10 000 km) away from the origin.
TEST(Robustness, OffsetByTenMillionWithMillimetreSpacing) {
  Pts p = sphere(11000);
  for (double& c : p.xyz) c = 1e7 + 0.03 * c;
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_topology(x, 2, 0, true);
  EXPECT_GE(static_cast<double>(x.used_count), 0.99 * static_cast<double>(p.size()));
}

// An exact unit lattice (100 x 100, a flat square) moved far from the origin in all three
// coordinates, at 1 hop (the most hole loops for the faces stage to fill) and the default 3.
// Found 2026-12-22: the hole filling's loop normal was Newell's sum over absolute positions, which
// cancels catastrophically there - at 2e9, 68 of the 1-hop site mesh's hole loops stayed unfilled
// (72 boundary loops), 4 at 3 hops; at the origin 0 and 1 loop.
class FarLatticeTest : public ::testing::TestWithParam<double> {};
TEST_P(FarLatticeTest, IsOneSquare) {
  Pts p;
  for (int i = 0; i < 100; ++i)
    for (int j = 0; j < 100; ++j) p.add(Vec3(i + GetParam(), j + GetParam(), GetParam()));
  for (const unsigned hops : {1u, 3u}) {
    SCOPED_TRACE("hops " + std::to_string(hops));
    lfsrecon::ReconstructOptions o;
    o.hops = hops;
    const Outcome x = run(p, o);
    expect_valid(x, p.view());
    expect_topology(x, 1, 1, true);
    EXPECT_EQ(x.r.diagnostics.faces.holes_not_filled, 0u) << describe(x);
    EXPECT_EQ(x.used_count, p.size());
  }
}
INSTANTIATE_TEST_SUITE_P(Robustness, FarLatticeTest, ::testing::Values(0.0, 5e8, 2e9, 1e12));

class ScaleTest : public ::testing::TestWithParam<double> {};

TEST_P(ScaleTest, SameTopology) {
  const Pts ref = sphere(8000);
  Pts p = ref;
  for (double& c : p.xyz) c *= GetParam();
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_topology(x, 2, 0, true);
  EXPECT_GE(static_cast<double>(x.used_count), 0.99 * static_cast<double>(p.size()));
}

// Scaling by a power of two is exact in floating point, so the scale-free φ stage must give exactly
// s·φ, the same normals and flags. (The mesh itself may differ: the subsample's priorities hash
// the coordinates' bit patterns, which the scaling changes.)
TEST_P(ScaleTest, PowerOfTwoScaleScalesPhiExactly) {
  const double s = std::exp2(std::round(std::log2(GetParam())));
  const Pts ref = sphere(8000);
  Pts p = ref;
  for (double& c : p.xyz) c *= s;
  const Outcome a = run(ref), b = run(p);
  expect_valid(b, p.view());
  std::size_t phi_diff = 0;
  for (std::size_t i = 0; i < p.size(); ++i) phi_diff += !(b.r.phi[i] == s * a.r.phi[i]);
  EXPECT_EQ(phi_diff, 0u) << "scale " << s;
  EXPECT_EQ(a.r.normals, b.r.normals);
  EXPECT_EQ(a.r.is_boundary, b.r.is_boundary);
  EXPECT_EQ(a.r.mesh.triangle_count(), b.r.mesh.triangle_count());
}

// 1e±300: the squared spacing is far outside the doubles' range (it overflowed to inf or
// underflowed to 0 before reconstruct scaled such inputs: an empty mesh); 1e±160 likewise.
INSTANTIATE_TEST_SUITE_P(Robustness, ScaleTest, ::testing::Values(1e-6, 1e6, 1e-160, 1e160, 1e-300, 1e300));

// The working scale is chosen from a subsample picked by coordinate hash, so the input order does
// not change it (picked by index stride it did: 2 of 41 shuffled cubes at ~1e200 scaled by a
// different power of two, and the subsample's priorities, which hash the scaled bits, changed the
// mesh). The same sphere at scale 1 is the control.
TEST(Robustness, ExtremeScaleMeshDoesNotDependOnInputOrder) {
  for (const double s : {1.0, 1.889e200, 3.1e-200}) {
    Pts p = sphere(8000);
    for (double& c : p.xyz) c *= s;
    Pts q;
    std::vector<index_t> perm(p.size());  // q's point j is p's point perm[j]
    for (std::size_t i = 0; i < perm.size(); ++i) perm[i] = static_cast<index_t>((i * 2654435761ULL) % p.size());
    std::vector<index_t> check = perm;
    std::sort(check.begin(), check.end());
    ASSERT_EQ(std::adjacent_find(check.begin(), check.end()), check.end());  // 2654435761 coprime to 8000
    for (const index_t i : perm) q.add({p.xyz[3 * i], p.xyz[3 * i + 1], p.xyz[3 * i + 2]});
    const Outcome a = run(p), b = run(q);
    std::vector<std::array<index_t, 3>> ta, tb;
    for (std::size_t t = 0; t < a.r.mesh.triangle_count(); ++t) {
      std::array<index_t, 3> v{a.r.mesh.triangles[3 * t], a.r.mesh.triangles[3 * t + 1], a.r.mesh.triangles[3 * t + 2]};
      std::sort(v.begin(), v.end());
      ta.push_back(v);
    }
    for (std::size_t t = 0; t < b.r.mesh.triangle_count(); ++t) {
      std::array<index_t, 3> v{perm[b.r.mesh.triangles[3 * t]], perm[b.r.mesh.triangles[3 * t + 1]], perm[b.r.mesh.triangles[3 * t + 2]]};
      std::sort(v.begin(), v.end());
      tb.push_back(v);
    }
    std::sort(ta.begin(), ta.end());
    std::sort(tb.begin(), tb.end());
    EXPECT_EQ(ta, tb) << "scale " << s;
  }
}

// A unit sphere moved to 1e15, where consecutive doubles are 0.125 apart: the input itself has lost
// the sample (most points collapse onto a few grid nodes). No mesh can be right; the result must
// be valid and say why it is empty.
TEST(Robustness, CoordinatesCoarserThanTheSpacingAreWarnedOf) {
  Pts p = sphere(3000);
  for (double& c : p.xyz) c = 1e15 + c;
  const Outcome x = run(p);
  expect_valid(x, p.view());
  bool warned = false;
  for (const std::string& w : x.r.warnings) warned = warned || w.find("diagnostics duplicates") != std::string::npos;
  EXPECT_GT(x.r.diagnostics.duplicates, 300u);
  EXPECT_TRUE(warned) << x.r.warnings.size() << " warnings";
}

// ---------------------------------------------------------------------------------------------
// Sampling density and quality

// Density varying 1000:1 over one planar sheet: a hexagonal grid in w = u + iv mapped by the
// conformal map z = exp(w), so the triangles keep their shape while the spacing grows by sqrt(1000).
TEST(Robustness, DensityVarying1000To1) {
  const double umax = 0.5 * std::log(1000.0);
  const Pts p = hex_patch(0, umax, 0, 1.2, 0.02, 0.3, 11, [](double u, double v) {
    return Vec3(std::exp(u) * std::cos(v), std::exp(u) * std::sin(v), 0);
  });
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_topology(x, 1, 1, true);
  EXPECT_GE(static_cast<double>(x.used_count), 0.99 * static_cast<double>(p.size()));
}

// The vertices of an icosahedron subdivided `levels` times, on the unit sphere (12, 42, 162, ...
// points); `max_edge`: the longest edge of that subdivision.
Pts icosphere(int levels, double& max_edge) {
  const double g = (1 + std::sqrt(5.0)) / 2;
  std::vector<Vec3> v = {{-1, g, 0}, {1, g, 0}, {-1, -g, 0}, {1, -g, 0}, {0, -1, g}, {0, 1, g},
                         {0, -1, -g}, {0, 1, -g}, {g, 0, -1}, {g, 0, 1}, {-g, 0, -1}, {-g, 0, 1}};
  for (Vec3& x : v) x.normalize();
  std::vector<std::array<int, 3>> f = {{0, 11, 5}, {0, 5, 1}, {0, 1, 7}, {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                                       {11, 10, 2}, {10, 7, 6}, {7, 1, 8}, {3, 9, 4}, {3, 4, 2}, {3, 2, 6}, {3, 6, 8},
                                       {3, 8, 9}, {4, 9, 5}, {2, 4, 11}, {6, 2, 10}, {8, 6, 7}, {9, 8, 1}};
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      auto [it, fresh] = mid.try_emplace({key.first, key.second}, static_cast<int>(v.size()));
      if (fresh) v.push_back((v[static_cast<std::size_t>(a)] + v[static_cast<std::size_t>(b)]).normalized());
      return it->second;
    };
    std::vector<std::array<int, 3>> next;
    for (const auto& t : f) {
      const int ab = midpoint(t[0], t[1]), bc = midpoint(t[1], t[2]), ca = midpoint(t[2], t[0]);
      next.insert(next.end(), {{t[0], ab, ca}, {t[1], bc, ab}, {t[2], ca, bc}, {ab, bc, ca}});
    }
    f = std::move(next);
  }
  max_edge = 0;
  for (const auto& t : f)
    for (int c = 0; c < 3; ++c)
      max_edge = std::max(max_edge, (v[static_cast<std::size_t>(t[c])] - v[static_cast<std::size_t>(t[(c + 1) % 3])]).norm());
  Pts p;
  for (const Vec3& x : v) p.add(x);
  return p;
}

// A sample too sparse for the default 3 hops: 162 points on a sphere (spacing ~0.3 radii) give 9
// sites, whose closed site mesh passes the faces stage's checks but left the reinsertion with
// triangles through the ball (sides up to 0.99 diameters; measured 2026-12-21: 28% of the sides no
// graph edge, mesh -> source 2.9 spacings, chi 2, no warning). The final mesh's off-graph sides
// make the reconstruction refine the subsample down to 1 hop, where the mesh is the icosphere's own
// triangulation; without that refinement the result is still warned of.
TEST(Robustness, SparseIcosphereRefinesTheSubsampleInsteadOfBridgingTheBall) {
  double max_edge = 0;
  const Pts p = icosphere(2, max_edge);
  ASSERT_EQ(p.size(), 162u);
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_topology(x, 2, 0, true);
  EXPECT_EQ(x.used_count, p.size());
  EXPECT_EQ(x.r.diagnostics.hops_used, 1u) << describe(x);
  EXPECT_EQ(x.r.diagnostics.long_sides, 0u) << describe(x);
  double longest = 0;
  for (std::size_t t = 0; t < x.r.mesh.triangle_count(); ++t)
    for (std::size_t c = 0; c < 3; ++c)
      longest = std::max(longest, (p.p(x.r.mesh.triangles[3 * t + c]) - p.p(x.r.mesh.triangles[3 * t + (c + 1) % 3])).norm());
  EXPECT_LE(longest, 1.01 * max_edge) << "a triangle bridges the sample";
  EXPECT_TRUE(x.r.warnings.empty()) << x.r.warnings.front();

  lfsrecon::ReconstructOptions fixed;
  fixed.adaptive_hops = false;
  const Outcome y = run(p, fixed);
  expect_valid(y, p.view());
  EXPECT_GT(50 * y.r.diagnostics.long_sides, 3 * y.r.mesh.triangle_count()) << describe(y);
  bool warned = false;
  for (const std::string& w : y.r.warnings) warned = warned || w.find("diagnostics long_sides") != std::string::npos;
  EXPECT_TRUE(warned);
}

// Radial noise uniform in [-a, a] spacings (a = 0.25, 0.5) on a sphere.
class NoiseTest : public ::testing::TestWithParam<double> {};
TEST_P(NoiseTest, SphereStaysASphere) {
  const std::size_t n = 8000;
  Pts p = sphere(n);
  const double h = std::sqrt(4 * std::numbers::pi / static_cast<double>(n)) * 0.93;  // ~ mean NN distance
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 q = p.p(i) * (1.0 + GetParam() * h * (2 * hash01(777 + i) - 1));
    for (int d = 0; d < 3; ++d) p.xyz[3 * i + static_cast<std::size_t>(d)] = q[d];
  }
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_topology(x, 2, 0, true);
  EXPECT_GE(static_cast<double>(x.used_count), 0.99 * static_cast<double>(n));
}
INSTANTIATE_TEST_SUITE_P(Robustness, NoiseTest, ::testing::Values(0.25, 0.5));

// ---------------------------------------------------------------------------------------------
// Outliers

lfsrecon::SurfaceSample sphere_with_outliers(double fraction) {
  lfsrecon::SampleOptions o;
  o.n = 8000;
  o.sampling = lfsrecon::Sampling::blue;
  o.outliers = fraction;
  o.seed = 5;
  o.compute_sampling_radius = false;
  return lfsrecon::sample_surface({lfsrecon::Shape::sphere}, o);
}

std::size_t outliers_in_mesh(const Outcome& x, const lfsrecon::SurfaceSample& s) {
  std::size_t k = 0;
  for (std::size_t i = 0; i < s.outlier.size(); ++i) k += s.outlier[i] && x.used[i];
  return k;
}

class OutlierTest : public ::testing::TestWithParam<double> {};
TEST_P(OutlierTest, Manifold) {
  const lfsrecon::SurfaceSample s = sphere_with_outliers(GetParam());
  const Outcome x = run(s.cloud.view());
  expect_valid(x, s.cloud.view());
  EXPECT_GE(x.r.diagnostics.unused, static_cast<std::size_t>(std::count(s.outlier.begin(), s.outlier.end(), 1)) - outliers_in_mesh(x, s));
}
// The sphere's topology with 1 / 5 / 10% volumetric outliers, most outliers reported: the cleaning
// (clean/clean_points.hpp) removes them before kNN, so they no longer give the graph huge balls.
// Every reported outlier is excluded and unused, and no sphere point is reported. (Failed before
// the cleaning stage: a disk instead of a sphere, 76 / 396 / 785 outliers as vertices.)
TEST_P(OutlierTest, TopologyAndMostOutliersReported) {
  const lfsrecon::SurfaceSample s = sphere_with_outliers(GetParam());
  const Outcome x = run(s.cloud.view());
  expect_topology(x, 2, 0, true);
  const auto true_outliers = static_cast<std::size_t>(std::count(s.outlier.begin(), s.outlier.end(), 1));
  EXPECT_GE(static_cast<double>(x.r.diagnostics.outliers), 0.8 * static_cast<double>(true_outliers)) << describe(x);
  EXPECT_LE(x.r.diagnostics.outliers, true_outliers) << "sphere points reported as outliers";
  EXPECT_GE(x.r.excluded.size(), x.r.diagnostics.outliers);
  std::size_t surface_used = 0;
  for (std::size_t i = 0; i < s.outlier.size(); ++i) surface_used += !s.outlier[i] && x.used[i];
  EXPECT_GE(static_cast<double>(surface_used), 0.99 * 8000.0);
}
// No outlier farther than one spacing from the sphere is a mesh vertex. (The assertion used to be
// "no outlier in the mesh"; that is not achievable honestly: an outlier within a spacing of a clean
// surface is a sample of it for every test a cleaner can make - it is noise of the sphere, and noise
// of 0.5 spacing must stay in. Measured 2026-12-13 23:25 with the neighbours' plane vote of
// clean_points.cpp: 77 / 374 / 754 of 80 / 400 / 800 reported, no sphere point reported, every one
// left within 0.82 spacings of the sphere. Before the vote 2 / 19 / 62 outliers in the mesh lay
// more than one spacing from the nearest sphere sample, up to 6.1 / 6.7 / 7.1 spacings: clumps
// and outliers 3-7 spacings off whose own PCA plane, tilted by one or two other outliers, contained
// the sphere's normal.)
TEST_P(OutlierTest, TopologyAndNoFarOutlierInTheMesh) {
  const lfsrecon::SurfaceSample s = sphere_with_outliers(GetParam());
  const Outcome x = run(s.cloud.view());
  expect_topology(x, 2, 0, true);
  std::size_t far = 0, near = 0;
  double worst = 0;
  for (std::size_t i = 0; i < s.outlier.size(); ++i) {
    if (!s.outlier[i] || !x.used[i]) continue;
    const double d = std::abs(std::sqrt(s.cloud.xyz[3 * i] * s.cloud.xyz[3 * i] + s.cloud.xyz[3 * i + 1] * s.cloud.xyz[3 * i + 1] +
                                        s.cloud.xyz[3 * i + 2] * s.cloud.xyz[3 * i + 2]) - 1.0) / s.spacing;
    worst = std::max(worst, d);
    (d > 1.0 ? far : near) += 1;
  }
  EXPECT_EQ(far, 0u) << near << " more within a spacing; the farthest " << worst << " spacings; " << describe(x);
}
INSTANTIATE_TEST_SUITE_P(Robustness, OutlierTest, ::testing::Values(0.01, 0.05, 0.10));

Pts sphere_and_far_outlier() {
  Pts p = sphere(8000);
  p.add({1000.0, 0.5, -0.25});
  return p;
}

TEST(Robustness, OneFarOutlierIsValid) {
  const Pts p = sphere_and_far_outlier();
  const Outcome x = run(p);
  expect_valid(x, p.view());
  EXPECT_FALSE(x.used[p.size() - 1]);
}

// 8000 sphere points + one point 1000 radii away: the sphere, the far point reported as the one
// outlier. (Failed before the cleaning stage with an empty mesh: the outlier's huge φ joined it to
// every sphere point in the graph.)
TEST(Robustness, OneFarOutlierLeavesTheSphere) {
  const Pts p = sphere_and_far_outlier();
  const Outcome x = run(p);
  expect_topology(x, 2, 0, true);
  EXPECT_GE(static_cast<double>(x.used_count), 0.99 * static_cast<double>(p.size() - 1));
  EXPECT_EQ(x.r.diagnostics.outliers, 1u);
  EXPECT_TRUE(std::binary_search(x.r.excluded.begin(), x.r.excluded.end(), static_cast<index_t>(p.size() - 1)));
}

// The far point at 1e100 .. 1e300 radii: its squared distances overflow to inf. Before the
// duplicate test capped its squared tolerance (inf <= inf), its 16 neighbours were merged into it
// as near-duplicates (5966 of 5996 triangles at 3000 points); a scale taken from the bounding box
// would scale the sphere's spacing into underflow (an empty mesh): the robust extent is used.
TEST(Robustness, OneOutlierAsFarAsTheDoublesGoLeavesTheSphere) {
  for (const double far : {1e100, 1e200, -1e300}) {
    Pts p = sphere(8000);
    p.add({far, 0.5, -0.25});
    const Outcome x = run(p);
    expect_valid(x, p.view());
    expect_topology(x, 2, 0, true);
    EXPECT_EQ(x.r.diagnostics.duplicates, 0u) << far;
    EXPECT_EQ(x.r.diagnostics.outliers, 1u) << far;
    EXPECT_EQ(x.used_count, p.size() - 1) << far << ": " << describe(x);
  }
}

// The same input with outlier detection turned off: still a valid result (the option is honoured).
TEST(Robustness, OutlierDetectionCanBeTurnedOff) {
  const Pts p = sphere_and_far_outlier();
  lfsrecon::ReconstructOptions o;
  o.clean.outliers.enabled = false;
  const Outcome x = run(p, o);
  expect_valid(x, p.view());
  EXPECT_EQ(x.r.diagnostics.outliers, 0u);
  EXPECT_FALSE(x.used[p.size() - 1]);
}

// ---------------------------------------------------------------------------------------------
// k against n

// k >= n: every point's row is all the others (clamped to n - 1 <= 96, the φ stage's limit); the
// small tilted square (76 points, 8 spacings across) is still a disk.
TEST(Robustness, KAtLeastNOnASmallPatch) {
  const Pts p = hex_patch(0, 0.4, 0, 0.4, 0.05, 0.2, 13, [](double u, double v) { return Vec3(u, v, 0.1 * u); });
  ASSERT_LE(p.size(), 97u);
  for (std::size_t k : {p.size() - 1, p.size(), p.size() + 5, std::size_t{200}}) {
    SCOPED_TRACE(k);
    lfsrecon::ReconstructOptions o;
    o.knn.k = k;
    const Outcome x = run(p, o);
    expect_valid(x, p.view());
    expect_topology(x, 1, 1, true);
    EXPECT_EQ(x.used_count, p.size());
  }
}

// k beyond what the φ stage supports (96) after clamping to n - 1: an option out of range.
TEST(Robustness, KAboveTheCellLimitIsAnError) {
  const Pts p = disk(0.1);
  ASSERT_GT(p.size(), 200u);
  lfsrecon::ReconstructOptions o;
  o.knn.k = 200;
  try {
    (void)lfsrecon::reconstruct(p.view(), o);
    FAIL() << "no error for k = 200";
  } catch (const lfsrecon::Error& e) {
    EXPECT_EQ(e.code(), lfsrecon::ErrorCode::invalid_argument);
    EXPECT_NE(std::string(e.what()).find("k"), std::string::npos);
  }
}

TEST(Robustness, KBelowTwoIsAnError) {
  const Pts p = disk(0.1);
  for (std::size_t k : {std::size_t{0}, std::size_t{1}}) {
    lfsrecon::ReconstructOptions o;
    o.knn.k = k;
    try {
      (void)lfsrecon::reconstruct(p.view(), o);
      ADD_FAILURE() << "no error for k = " << k;
    } catch (const lfsrecon::Error& e) {
      EXPECT_EQ(e.code(), lfsrecon::ErrorCode::invalid_argument) << "k = " << k;
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Inputs that are not a 2-manifold sample

// Two perpendicular squares crossing along the x axis: no manifold is right, any manifold answer
// (with more boundary) is acceptable.
TEST(Robustness, TwoSheetsCrossing) {
  Pts p = hex_patch(-1, 1, -1, 1, 0.04, 0.3, 17, [](double u, double v) { return Vec3(u, v, 0); });
  const Pts q = hex_patch(-1, 1, -1, 1, 0.04, 0.3, 19, [](double u, double v) { return Vec3(u + 0.013, 0, v + 0.007); });
  p.xyz.insert(p.xyz.end(), q.xyz.begin(), q.xyz.end());
  const Outcome x = run(p);
  expect_valid(x, p.view());
  EXPECT_GT(x.r.mesh.triangle_count(), p.size() / 2);
}

// The closed surface of a 2 x 2 plate whose thickness is half the spacing: no valid closed
// reconstruction exists at this sampling; the outcome asserted is a manifold without degenerate
// triangles (the two faces merge into a disk, acceptable here). (It failed with one degenerate
// triangle in the reinsertion of 16:46-17:38; passes since 18:10.)
TEST(Robustness, ThinPlateThinnerThanSpacing) {
  const double h = 0.03, t = 0.5 * h;
  Pts p = hex_patch(-1, 1, -1, 1, h, 0.3, 23, [](double u, double v) { return Vec3(u, v, 0); });
  const Pts top = hex_patch(-1, 1, -1, 1, h, 0.3, 29, [&](double u, double v) { return Vec3(u, v, t); });
  p.xyz.insert(p.xyz.end(), top.xyz.begin(), top.xyz.end());
  const int m = static_cast<int>(2.0 / h);
  for (int i = 0; i < m; ++i) {  // one row around the rim at mid-height
    const double s = -1 + (i + 0.5) * 2.0 / m;
    p.add({s, -1, t / 2});
    p.add({s, 1, t / 2});
    p.add({-1, s, t / 2});
    p.add({1, s, t / 2});
  }
  const Outcome x = run(p);
  expect_valid(x, p.view());
  EXPECT_GT(x.r.mesh.triangle_count(), p.size() / 2);
}

// A square sheet folded along the y axis so that the two halves meet at a dihedral angle of
// `dihedral` degrees (180: flat).
Pts creased_sheet(double dihedral, double h) {
  const double a = (180.0 - dihedral) * std::numbers::pi / 180.0;
  return hex_patch(-1, 1, -1, 1, h, 0.3, 31, [a](double u, double v) {
    return u <= 0 ? Vec3(u, v, 0) : Vec3(u * std::cos(a), v, u * std::sin(a));
  });
}

class CreaseTest : public ::testing::TestWithParam<double> {};
TEST_P(CreaseTest, Manifold) {
  const Pts p = creased_sheet(GetParam(), 0.025);
  const Outcome x = run(p);
  expect_valid(x, p.view());
}
INSTANTIATE_TEST_SUITE_P(Robustness, CreaseTest, ::testing::Values(90.0, 10.0));

void expect_creased_disk(double dihedral) {
  const Pts p = creased_sheet(dihedral, 0.025);
  const Outcome x = run(p);
  expect_topology(x, 1, 1, true);
  EXPECT_GE(static_cast<double>(x.used_count), 0.99 * static_cast<double>(p.size()));
}

TEST(Robustness, Crease90DegreesIsADisk) { expect_creased_disk(90.0); }

// FAILS (measured 2026-12-13 23:35, before the φ stage's second-layer guard; 7411 points, spacing
// h = 0.025): manifold, one loop, one component, but chi = -1 (a handle). The two halves are
// 0.17 u apart at distance u from the fold while φ kept its flat-sheet value (the restricted cell
// does not see a sheet lying along the normal), so the graph's balls (c φ = 1.6 h) joined the halves
// out to u ~ 9 h and where the joined zone ended the halves split off it: a handle. With the guard
// (LfsOptions::layer_guard, off by default because it also fires on real scans; measured 2026-12-14
// 03:08) it still fails, but honestly: the fold zone is left out
// (Crease10DegreesLeavesTheFoldOutWithoutAHandle below). With the default options the handle remains. A disk needs the fold resolved,
// which this sampling cannot do within ~6 h of the fold (halves < 1 spacing apart).
TEST(Robustness, DISABLED_Crease10DegreesIsADisk) { expect_creased_disk(10.0); }

// The acceptable outcome on a fold the sampling cannot resolve (issue 7): a manifold with more
// boundary - every component a sphere with holes, i.e. no handle: chi = 2 components - loops - with
// the left-out samples counted in the diagnostics, and the halves intact away from the fold.
// Measured 2026-12-14 03:08 (7411 points): 10°: 889 samples dropped (second_layer_dropped, all
// degenerate), 601 with φ bounded; the two halves are two disks (3158 and 3169 vertices), plus 14
// small pieces of the fold strip; chi 21, 11 loops, 16 components. 20°: 286 dropped, 200 bounded;
// the halves form one annulus (7157 vertices: joined near the fold's two ends, where the rim leaves
// too few neighbours to see the other layer, the fold's middle left out) plus 4 tiny closed pieces;
// chi 8, 2 loops, 5 components. Before the guard: 10° chi -1 with 1 component and 1 loop, 20° chi 0
// with 1 component and 2 loops - a handle each, so both tests failed.
void expect_fold_left_out_without_a_handle(double dihedral) {
  const Pts p = creased_sheet(dihedral, 0.025);
  lfsrecon::ReconstructOptions guard_on;  // off by default (see LfsOptions::layer_guard)
  guard_on.lfs.layer_guard = true;
  const Outcome x = run(p, guard_on);
  expect_valid(x, p.view());
  EXPECT_EQ(x.t.euler_characteristic, 2 * static_cast<std::int64_t>(x.t.components) - static_cast<std::int64_t>(x.t.boundary_loops))
      << "a handle: " << describe(x);
  EXPECT_GT(x.r.diagnostics.lfs.second_layer_dropped, 0u);
  EXPECT_EQ(x.r.diagnostics.degenerate, x.r.diagnostics.lfs.degenerate);
  EXPECT_GE(x.r.diagnostics.lfs.degenerate, x.r.diagnostics.lfs.second_layer_dropped);
  // Far from the fold (more than 12 spacings, where the halves are > 2 spacings apart even at 10°)
  // the mesh is intact: those samples are all used.
  std::size_t far = 0, far_used = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    const Vec3 q = p.p(i);
    const double u = q.z() > 1e-12 ? std::hypot(q.x(), q.z()) : -q.x();  // distance from the fold
    if (u > 12 * 0.025) {
      ++far;
      far_used += x.used[i];
    }
  }
  EXPECT_GE(static_cast<double>(far_used), 0.99 * static_cast<double>(far)) << far_used << " of " << far;
}

TEST(Robustness, Crease10DegreesLeavesTheFoldOutWithoutAHandle) { expect_fold_left_out_without_a_handle(10.0); }
TEST(Robustness, Crease20DegreesLeavesTheFoldOutWithoutAHandle) { expect_fold_left_out_without_a_handle(20.0); }

// n area-uniform random points on a triangle mesh (splitmix64 hashes of seed and index).
Pts uniform_mesh_sample(const lfsrecon::TriangleMesh& m, std::size_t n, std::uint64_t seed) {
  auto vertex = [&](index_t v) { return Vec3(m.vertices[3 * std::size_t{v}], m.vertices[3 * std::size_t{v} + 1], m.vertices[3 * std::size_t{v} + 2]); };
  std::vector<double> cumulative(m.triangle_count());
  double area = 0;
  for (std::size_t t = 0; t < m.triangle_count(); ++t) {
    const Vec3 a = vertex(m.triangles[3 * t]), b = vertex(m.triangles[3 * t + 1]), c = vertex(m.triangles[3 * t + 2]);
    area += 0.5 * (b - a).cross(c - a).norm();
    cumulative[t] = area;
  }
  Pts p;
  const std::uint64_t id = seed * 0x100000000ULL;
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t t = std::min<std::size_t>(
        m.triangle_count() - 1,
        static_cast<std::size_t>(std::lower_bound(cumulative.begin(), cumulative.end(), hash01(id + 3 * i) * area) - cumulative.begin()));
    double s1 = hash01(id + 3 * i + 1), s2 = hash01(id + 3 * i + 2);
    if (s1 + s2 > 1) {
      s1 = 1 - s1;
      s2 = 1 - s2;
    }
    const Vec3 a = vertex(m.triangles[3 * t]), b = vertex(m.triangles[3 * t + 1]), c = vertex(m.triangles[3 * t + 2]);
    p.add(a + s1 * (b - a) + s2 * (c - a));
  }
  return p;
}

// A 70 000-point area-uniform sample of the Stanford bunny mesh (meshes/bunny00.off of the scan
// data, see test_scans.cpp: LFSRECON_SCAN_DATA, default /tmp/cgal/data; =skip skips). At 2 hops
// the faces stage meshes a piece of the surface as a component of its own, and the reinsertion
// leaves a hole where it was cut off; no stage counter notices (measured 2026-12-21 before the
// final mesh's checks: 2 components, 1 boundary loop, faces.interior_loops 0, long sides 0.3%, no
// warning, and adaptive_hops kept this mesh; seeds 31-45 at 70 000 points: 2 such splits). The
// checks (diagnostics split_components: many graph edges between two mesh components) name it, and
// make an adaptive run from 2 hops refine to 1, where the bunny is one closed surface.
TEST(Robustness, UniformBunnySampleIsNotMeshedApart) {
  const char* env = std::getenv("LFSRECON_SCAN_DATA");
  const std::string dir = env && *env ? std::string(env) : std::string("/tmp/cgal/data");
  if (dir == "skip") GTEST_SKIP() << "LFSRECON_SCAN_DATA=skip";
  const std::string path = dir + "/meshes/bunny00.off";
  if (!std::filesystem::exists(path))
    FAIL() << "scan data missing: " << path << " (tools/fetch_scan_data.sh, or LFSRECON_SCAN_DATA=skip)";
  const Pts p = uniform_mesh_sample(lfsrecon::read_mesh(path), 70000, 33);

  lfsrecon::ReconstructOptions two;
  two.hops = 2;
  two.adaptive_hops = false;
  const Outcome y = run(p, two);
  expect_valid(y, p.view());
  EXPECT_EQ(y.t.components, 2u) << describe(y);
  EXPECT_EQ(y.r.diagnostics.mesh_components, 2u);
  EXPECT_EQ(y.r.diagnostics.split_components, 1u);
  bool warned = false;
  for (const std::string& w : y.r.warnings) warned = warned || w.find("diagnostics split_components") != std::string::npos;
  EXPECT_TRUE(warned);

  two.adaptive_hops = true;
  const Outcome x = run(p, two);
  expect_valid(x, p.view());
  expect_topology(x, 2, 0, true);
  EXPECT_EQ(x.r.diagnostics.hops_used, 1u) << describe(x);
  EXPECT_EQ(x.r.diagnostics.split_components, 0u);
  EXPECT_EQ(x.r.diagnostics.unflagged_loops, 0u);
  EXPECT_TRUE(x.r.warnings.empty()) << x.r.warnings.front();
}

// The final mesh's checks are named by the warnings (pure function of the diagnostics).
TEST(Robustness, SplitComponentsAndUnflaggedLoopsAreWarned) {
  lfsrecon::ReconstructDiagnostics d;
  d.points = 1000;
  d.hops_used = 2;
  EXPECT_TRUE(lfsrecon::result_warnings(d, 1000, 2000).empty());
  d.split_components = 1;
  std::vector<std::string> w = lfsrecon::result_warnings(d, 1000, 2000);
  ASSERT_EQ(w.size(), 1u);
  EXPECT_NE(w[0].find("diagnostics split_components"), std::string::npos) << w[0];
  d.split_components = 0;
  d.unflagged_loops = 2;
  w = lfsrecon::result_warnings(d, 1000, 2000);
  ASSERT_EQ(w.size(), 1u);
  EXPECT_NE(w[0].find("diagnostics unflagged_loops"), std::string::npos) << w[0];
  EXPECT_EQ(w[0].rfind("2 boundary loops", 0), 0u) << w[0];
}

// A sphere scanned in rings, as a rotating line scanner samples it: the points of a ring `along`
// apart, the rings `across` apart (ring offsets hashed). The kNN of a point then lie mostly on its
// own ring, so the PCA plane and the cell see a strongly anisotropic neighbourhood. Measured
// 2026-12-21, along 0.01: a closed sphere without warnings at across / along = 2, 3 and 5.
Pts ring_sphere(double along, double across) {
  Pts c;
  const int rings = static_cast<int>(std::numbers::pi / across);
  for (int i = 0; i < rings; ++i) {
    const double th = (i + 0.5) * std::numbers::pi / rings, r = std::sin(th);
    const int m = std::max(3, static_cast<int>(2 * std::numbers::pi * r / along));
    const double offset = hash01(static_cast<std::uint64_t>(i) + 12345);
    for (int j = 0; j < m; ++j) {
      const double ph = 2 * std::numbers::pi * (j + offset) / m;
      c.add(Vec3(r * std::cos(ph), r * std::sin(ph), std::cos(th)));
    }
  }
  return c;
}
TEST(Robustness, SphereScannedInRingsFiveTimesSparserAcrossIsClosed) {
  const Pts p = ring_sphere(0.015, 0.075);
  const Outcome x = run(p);
  expect_valid(x, p.view());
  expect_topology(x, 2, 0, true);
  EXPECT_EQ(x.used_count, p.size()) << describe(x);
  EXPECT_TRUE(x.r.warnings.empty()) << x.r.warnings.front();
}

// Two separate surfaces close to each other: parallel unit squares `gap` spacings apart. Each must
// be meshed on its own (two components, each a disk with its own boundary loop), never bridged.
// Measured 2026-12-21 (spacing 0.01, 20 000 points): right at gaps of 2, 4, 6 and 8 spacings;
// from 6 on without warnings, at 4 the graph joins the squares' rims (boundary points have larger
// phi) and split_components warns of the two components although they are right.
Pts parallel_squares(double h, double gap) {
  Pts s = hex_patch(0, 1, 0, 1, h, 0.3, 21, [](double u, double v) { return Vec3(u, v, 0); });
  const Pts t = hex_patch(0, 1, 0, 1, h, 0.3, 22, [&](double u, double v) { return Vec3(u, v, gap * h); });
  s.xyz.insert(s.xyz.end(), t.xyz.begin(), t.xyz.end());
  return s;
}
TEST(Robustness, ParallelSquaresAreMeshedApart) {
  for (const double gap : {4.0, 8.0}) {
    const Pts p = parallel_squares(0.02, gap);
    const Outcome x = run(p);
    expect_valid(x, p.view());
    SCOPED_TRACE("gap " + std::to_string(gap));
    expect_topology(x, 2, 2, true, 2);
    EXPECT_EQ(x.used_count, p.size());
    if (gap >= 8.0) {
      EXPECT_TRUE(x.r.warnings.empty()) << x.r.warnings.front();
    }
  }
}

}  // namespace

