// Step 6 (faces) and the mesh_ops helpers: site meshes built from brute-force graphs and regions on
// analytic samples must have the surface's topology and be manifold.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <vector>

#include <tbb/global_control.h>

#include "lfsrecon/adjacency/site_adjacency.hpp"
#include "lfsrecon/faces/mesh_ops.hpp"
#include "lfsrecon/faces/site_faces.hpp"
#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/graph/csr_graph.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"

#include "helpers/meshing_fixtures.hpp"
// ---- end of test helpers ----

namespace {
using lfsrecon::Triangle;

void expect_manifold(const mt::Topo& t) {
  EXPECT_EQ(t.over_edges, 0u);
  EXPECT_EQ(t.non_manifold_vertices, 0u);
  EXPECT_EQ(t.duplicates, 0u);
  EXPECT_EQ(t.degenerate, 0u);
}

// A manifold disk in one piece: chi 1, one boundary loop, one component.
void expect_one_disk(const mt::Topo& t) {
  expect_manifold(t);
  EXPECT_EQ(t.euler, 1);
  EXPECT_EQ(t.loops, 1u);
  EXPECT_EQ(t.components, 1u);
}

TEST(MeshOps, OrientAndLoopsOfAFan) {
  // Hexagonal fan around 0 with two triangles reversed: orientation fixes them, one loop of 6.
  std::vector<Triangle> t{{0, 1, 2}, {0, 3, 2}, {0, 3, 4}, {0, 4, 5}, {0, 6, 5}, {0, 6, 1}};
  const auto rep = lfsrecon::orient_triangles(t);
  EXPECT_EQ(rep.components, 1u);
  EXPECT_TRUE(rep.orientable());
  EXPECT_TRUE(mt::topo(t).consistent);
  const auto loops = lfsrecon::boundary_loops(t);
  ASSERT_EQ(loops.size(), 1u);
  EXPECT_EQ(loops[0].size(), 6u);
  EXPECT_EQ(lfsrecon::count_non_manifold_vertices(t), 0u);
}

TEST(MeshOps, RemovePinchKeepsLargerFan) {
  // Two fans at vertex 0: a 3-triangle fan and a single triangle touching only at 0.
  std::vector<Triangle> t{{0, 1, 2}, {0, 2, 3}, {0, 3, 4}, {0, 5, 6}};
  EXPECT_EQ(lfsrecon::count_non_manifold_vertices(t), 1u);
  EXPECT_EQ(lfsrecon::remove_pinches(t), 1u);
  EXPECT_EQ(t.size(), 3u);
  EXPECT_EQ(lfsrecon::count_non_manifold_vertices(t), 0u);
}

TEST(MeshOps, MoebiusBandOfTrianglesIsNonOrientable) {
  // A closed strip of 5 quads (10 triangles) glued with a half twist.
  std::vector<Triangle> t;
  const int q = 5;
  auto top = [&](int i) { return static_cast<lfsrecon::index_t>(i % q); };
  auto bot = [&](int i) { return static_cast<lfsrecon::index_t>(q + i % q); };
  for (int i = 0; i < q; ++i) {
    const bool last = i == q - 1;
    const auto a = top(i), b = bot(i);
    const auto c = last ? bot(0) : top(i + 1), d = last ? top(0) : bot(i + 1);  // twist at the end
    t.push_back({a, b, c});
    t.push_back({b, d, c});
  }
  const auto rep = lfsrecon::orient_triangles(t);
  EXPECT_EQ(rep.non_orientable_components, 1u);
  EXPECT_EQ(lfsrecon::boundary_loops(t).size(), 1u);
}

TEST(SiteFaces, PlanarDiskIsOneDisk) {
  const mt::Sample s = mt::planar_disk(1.0, 0.05, 0.3);
  const auto c = mt::site_chain(s, 1.6 * 0.05, 3);
  const mt::Topo t = mt::topo(c.mesh.triangles);
  expect_manifold(t);
  EXPECT_EQ(c.mesh.diagnostics.interior_loops, 0u);
  EXPECT_EQ(c.mesh.diagnostics.holes_not_filled, 0u);
  EXPECT_EQ(t.euler, 1);
  EXPECT_EQ(t.loops, 1u);
  EXPECT_EQ(c.mesh.boundary_loops.size(), 1u);
  EXPECT_EQ(t.components, 1u);
  EXPECT_TRUE(t.consistent);
  EXPECT_TRUE(c.mesh.orientable);
  // Nearly every site is a vertex (only isolated outliers could be missing).
  EXPECT_LE(c.mesh.diagnostics.isolated_sites, c.adj.sites.size() / 50);
}

TEST(SiteFaces, ExactLatticeDisk) {
  // No jitter: many exactly co-circular site quadruples, umbrellas disagree, holes get filled.
  const mt::Sample s = mt::planar_disk(1.0, 0.05, 0.0);
  const auto c = mt::site_chain(s, 1.05 * 0.05, 3);
  const mt::Topo t = mt::topo(c.mesh.triangles);
  expect_manifold(t);
  EXPECT_EQ(t.euler, 1);
  EXPECT_EQ(t.loops, 1u);
}

TEST(SiteFaces, SphereIsClosedGenusZero) {
  const mt::Sample s = mt::sphere(3000);
  const double h = std::sqrt(4 * std::numbers::pi / 3000.0);
  const auto c = mt::site_chain(s, 1.6 * h, 3);
  const mt::Topo t = mt::topo(c.mesh.triangles);
  expect_manifold(t);
  EXPECT_EQ(c.mesh.diagnostics.interior_loops, 0u);
  EXPECT_EQ(c.mesh.diagnostics.holes_not_filled, 0u);
  EXPECT_EQ(t.euler, 2);
  EXPECT_EQ(t.boundary_edges, 0u);
  EXPECT_TRUE(c.mesh.boundary_loops.empty());
  EXPECT_TRUE(c.mesh.orientable);
  EXPECT_TRUE(t.consistent);
  EXPECT_EQ(c.mesh.diagnostics.isolated_sites, 0u);
}

TEST(SiteFaces, TorusIsClosedGenusOne) {
  const mt::Sample s = mt::torus(1.0, 0.35, 0.05);
  const auto c = mt::site_chain(s, 1.6 * 0.05, 3);
  const mt::Topo t = mt::topo(c.mesh.triangles);
  expect_manifold(t);
  EXPECT_EQ(c.mesh.diagnostics.interior_loops, 0u);
  EXPECT_EQ(c.mesh.diagnostics.holes_not_filled, 0u);
  EXPECT_EQ(t.euler, 0);
  EXPECT_EQ(t.boundary_edges, 0u);
  EXPECT_TRUE(t.consistent);
}

TEST(SiteFaces, CylinderHasTwoLoops) {
  const mt::Sample s = mt::cylinder(0.5, 1.5, 0.05);
  const auto c = mt::site_chain(s, 1.6 * 0.05, 3);
  const mt::Topo t = mt::topo(c.mesh.triangles);
  expect_manifold(t);
  EXPECT_EQ(c.mesh.diagnostics.interior_loops, 0u);
  EXPECT_EQ(c.mesh.diagnostics.holes_not_filled, 0u);
  EXPECT_EQ(t.euler, 0);
  EXPECT_EQ(t.loops, 2u);
  EXPECT_EQ(c.mesh.boundary_loops.size(), 2u);
  EXPECT_TRUE(c.mesh.orientable);
  EXPECT_TRUE(t.consistent);
}

TEST(SiteFaces, MoebiusHasOneLoopAndIsNonOrientable) {
  const mt::Sample s = mt::moebius(1.0, 0.35, 0.04);
  const auto c = mt::site_chain(s, 1.6 * 0.04, 2);
  const mt::Topo t = mt::topo(c.mesh.triangles);
  expect_manifold(t);
  EXPECT_EQ(c.mesh.diagnostics.interior_loops, 0u);
  EXPECT_EQ(c.mesh.diagnostics.holes_not_filled, 0u);
  EXPECT_EQ(t.euler, 0);
  EXPECT_EQ(t.loops, 1u);
  EXPECT_EQ(c.mesh.boundary_loops.size(), 1u);
  EXPECT_FALSE(c.mesh.orientable);
  EXPECT_EQ(c.mesh.diagnostics.non_orientable_components, 1u);
}

// A site whose normal is wrong (here: lying in the surface) projects its candidates onto a plane
// across the surface, so its umbrella agrees with no neighbour's; the hole around it is filled
// without it. It must still end up in the mesh (absorbed by a 1-to-3 split), topology unchanged.
TEST(SiteFaces, SiteWithBadNormalIsAbsorbed) {
  mt::Sample s = mt::planar_disk(1.0, 0.05, 0.3);
  const auto g = mt::radius_graph(s, 1.6 * 0.05);
  const auto r = mt::regions(g, 3);
  const auto adj = lfsrecon::site_adjacency(g, r.sites, r.owner);
  // The site nearest the centre gets a normal in the plane of the disk.
  std::size_t centre = 0;
  for (std::size_t i = 1; i < adj.sites.size(); ++i)
    if (s.p(adj.sites[i]).squaredNorm() < s.p(adj.sites[centre]).squaredNorm()) centre = i;
  const std::size_t pc = adj.sites[centre];
  s.normals[3 * pc] = 1.0f, s.normals[3 * pc + 1] = 0.0f, s.normals[3 * pc + 2] = 0.0f;
  const lfsrecon::SiteMesh mesh = lfsrecon::site_faces(s.view(), s.normals, adj);
  const mt::Topo t = mt::topo(mesh.triangles);
  expect_one_disk(t);
  EXPECT_EQ(mesh.diagnostics.isolated_sites, 0u);
  EXPECT_GE(mesh.diagnostics.sites_absorbed, 1u);
  bool in_mesh = false;
  for (const Triangle& tr : mesh.triangles)
    in_mesh |= std::find(tr.begin(), tr.end(), static_cast<lfsrecon::index_t>(pc)) != tr.end();
  EXPECT_TRUE(in_mesh);
}

// The same at the boundary: a rim site with a wrong normal is attached onto the boundary edge it
// lies beyond (or split into a triangle it lies over); the disk stays one disk.
TEST(SiteFaces, RimSiteWithBadNormalIsAbsorbed) {
  mt::Sample s = mt::planar_disk(1.0, 0.05, 0.3);
  const auto g = mt::radius_graph(s, 1.6 * 0.05);
  const auto r = mt::regions(g, 3);
  const auto adj = lfsrecon::site_adjacency(g, r.sites, r.owner);
  std::size_t rim = 0;
  for (std::size_t i = 1; i < adj.sites.size(); ++i)
    if (s.p(adj.sites[i]).squaredNorm() > s.p(adj.sites[rim]).squaredNorm()) rim = i;
  const std::size_t pr = adj.sites[rim];
  const Eigen::Vector3d radial = s.p(pr).normalized();
  for (int d = 0; d < 3; ++d) s.normals[3 * pr + static_cast<std::size_t>(d)] = static_cast<float>(radial[d]);
  const lfsrecon::SiteMesh mesh = lfsrecon::site_faces(s.view(), s.normals, adj);
  const mt::Topo t = mt::topo(mesh.triangles);
  expect_one_disk(t);
  EXPECT_EQ(mesh.diagnostics.isolated_sites, 0u);
  bool in_mesh = false;
  for (const Triangle& tr : mesh.triangles)
    in_mesh |= std::find(tr.begin(), tr.end(), static_cast<lfsrecon::index_t>(pr)) != tr.end();
  EXPECT_TRUE(in_mesh);
}

// A row of sites whose normals are wrong (in the surface's plane) leaves a long narrow hole: its
// loop runs around the whole row, longer than max_fill_loop, though no point of it is near the
// sample's front. Such a slit is filled (its patch is narrow and fewer than half of its sites'
// regions hold a boundary-flagged point), and the row's sites are absorbed: one disk. Found on mesh
// vertex sets (libcgal-demo's knot1, fandisk), where rows of disagreeing umbrellas left 13-17-site
// slits and a false boundary loop. The disk's own rim, flagged, is not filled.
TEST(SiteFaces, LongNarrowSlitInsideTheSampleIsFilled) {
  mt::Sample s = mt::planar_disk(1.0, 0.05, 0.3);
  const auto g = mt::radius_graph(s, 1.6 * 0.05);
  const auto r = mt::regions(g, 3);
  const auto adj = lfsrecon::site_adjacency(g, r.sites, r.owner);
  std::vector<std::uint8_t> flags(s.size(), 0);
  for (std::size_t i = 0; i < s.size(); ++i) flags[i] = s.p(i).norm() > 1.0 - 1.5 * 0.05;
  std::vector<lfsrecon::index_t> row;
  for (const lfsrecon::index_t p : adj.sites)
    if (std::fabs(s.p(p).y()) < 0.1 && std::fabs(s.p(p).x()) < 0.5) row.push_back(p);
  ASSERT_GE(row.size(), 3u);
  for (const lfsrecon::index_t p : row) s.normals[3 * p] = 1.0f, s.normals[3 * p + 1] = 0.0f, s.normals[3 * p + 2] = 0.0f;
  const lfsrecon::SiteFacesOptions defaults;
  // Without the slit rule the hole stays open: the test input shows the defect.
  lfsrecon::SiteFacesOptions short_only;
  short_only.max_fill_loop_narrow = short_only.max_fill_loop;
  const lfsrecon::SiteMesh before = lfsrecon::site_faces(s.view(), s.normals, adj, flags, short_only);
  ASSERT_EQ(mt::topo(before.triangles).loops, 2u);
  bool long_loop = false;
  for (const auto& loop : before.boundary_loops) long_loop |= loop.size() > defaults.max_fill_loop && loop.size() < 40;
  ASSERT_TRUE(long_loop);
  const lfsrecon::SiteMesh mesh = lfsrecon::site_faces(s.view(), s.normals, adj, flags, defaults);
  const mt::Topo t = mt::topo(mesh.triangles);
  expect_one_disk(t);
  EXPECT_EQ(mesh.diagnostics.interior_loops, 0u);
  EXPECT_TRUE(t.consistent);
  // The same hole with its sites' regions flagged (a real narrow hole's rim) stays open.
  std::vector<std::uint8_t> rim_flags = flags;
  for (std::size_t i = 0; i < s.size(); ++i) rim_flags[i] |= std::fabs(s.p(i).y()) < 0.3 && std::fabs(s.p(i).x()) < 0.7;
  const lfsrecon::SiteMesh kept = lfsrecon::site_faces(s.view(), s.normals, adj, rim_flags, defaults);
  EXPECT_EQ(mt::topo(kept.triangles).loops, 2u);
}

// A hole whose loop folds over itself in its Newell plane (here around a strip of sites with wrong
// normals along 200 degrees of a great circle of the sphere) has no triangulation that is positive
// in that plane; the fill then asks each patch triangle to face the mesh beside its corners
// instead. Measured before that second try: the 43-site loop stayed open (euler 1, one loop). Seen
// on libcgal-demo's mushroom.off (a 10-site hole on the cap's rim) and in the limbs of armadillo,
// camel and man.
TEST(SiteFaces, HoleFoldedInItsNewellPlaneIsFilled) {
  mt::Sample s = mt::sphere(3000);
  const double h = std::sqrt(4 * std::numbers::pi / 3000.0);
  const auto g = mt::radius_graph(s, 1.6 * h);
  const auto r = mt::regions(g, 2);
  const auto adj = lfsrecon::site_adjacency(g, r.sites, r.owner);
  const double half_arc = 100.0 * std::numbers::pi / 180.0;
  std::size_t bad = 0;
  for (const lfsrecon::index_t p : adj.sites) {
    const Eigen::Vector3d x = s.p(p);
    const double ang = std::atan2(x.y(), x.x());
    if (std::fabs(x.z()) < 0.1 && std::fabs(ang) < half_arc) {
      // The tangent along the circle: the site's umbrella is built across the surface.
      s.normals[3 * p] = static_cast<float>(-std::sin(ang));
      s.normals[3 * p + 1] = static_cast<float>(std::cos(ang));
      s.normals[3 * p + 2] = 0.0f;
      ++bad;
    }
  }
  ASSERT_GE(bad, 8u);
  const std::vector<std::uint8_t> flags(s.size(), 0);  // no boundary anywhere
  const lfsrecon::SiteMesh mesh = lfsrecon::site_faces(s.view(), s.normals, adj, flags);
  const mt::Topo t = mt::topo(mesh.triangles);
  expect_manifold(t);
  EXPECT_EQ(t.euler, 2);
  EXPECT_EQ(t.loops, 0u);
  EXPECT_EQ(t.components, 1u);
  EXPECT_TRUE(t.consistent);
  EXPECT_TRUE(mesh.orientable);
  EXPECT_LE(mesh.diagnostics.isolated_sites, bad);
}

// A closed thin part: a disk of radius rd thickened by rho (two flat faces joined by a half-torus
// rim), hexagonal grids of spacing h with jitter, exact normals.
mt::Sample thick_disk(double rd, double rho, double h, double jitter) {
  mt::Sample s;
  std::uint64_t id = 0;
  const int m = static_cast<int>(rd / h) + 2;
  for (const int side : {-1, 1})
    for (int j = -2 * m; j <= 2 * m; ++j)
      for (int i = -2 * m; i <= 2 * m; ++i) {
        double x = (i + 0.5 * (j & 1) + (side > 0 ? 0.25 : 0.0)) * h, y = j * h * std::sqrt(3.0) / 2;
        x += jitter * h * (mt::hash01(++id) - 0.5);
        y += jitter * h * (mt::hash01(++id) - 0.5);
        if (x * x + y * y < rd * rd) s.add({x, y, side * rho}, {0, 0, static_cast<double>(side)});
      }
  const int na = static_cast<int>(std::round(2 * std::numbers::pi * rd / h));
  const int nb = static_cast<int>(std::round(std::numbers::pi * rho / h));
  for (int i = 0; i < na; ++i)
    for (int j = 0; j < nb; ++j) {
      const double a = 2 * std::numbers::pi * (i + jitter * (mt::hash01(++id) - 0.5)) / na;
      const double b = std::numbers::pi * (-0.5 + (j + 0.5 + 0.3 * jitter * (mt::hash01(++id) - 0.5)) / nb);
      const Eigen::Vector3d nrm(std::cos(b) * std::cos(a), std::cos(b) * std::sin(a), std::sin(b));
      s.add(Eigen::Vector3d(rd * std::cos(a), rd * std::sin(a), 0) + rho * nrm, nrm);
    }
  return s;
}

// A part thinner than the site spacing (thickness 6 h, sites about 7 h apart at 3 hops), like the
// bunny's ear tip: the umbrellas of a flat face's sites reach past the rim to sites of the other
// face, and all corners agreed on a chord from a top site to a bottom site over a rim pair whose
// regions share a long interface - through the part's mid-plane (measured before the flip rule:
// one such chord, 6.8 h long, 1.0 rho from the surface). The site mesh must wrap the rim instead:
// no edge joins the two flat faces, nothing as deep as the mid-plane, still closed genus 0.
TEST(SiteFaces, ThinPartIsWrappedAroundItsRimNotCutThrough) {
  const double rd = 0.6, rho = 0.06, h = 0.02;
  const mt::Sample s = thick_disk(rd, rho, h, 0.4);
  const auto c = mt::site_chain(s, 1.6 * h, 3);
  const mt::Topo t = mt::topo(c.mesh.triangles);
  expect_manifold(t);
  EXPECT_EQ(t.euler, 2);
  EXPECT_EQ(t.boundary_edges, 0u);
  EXPECT_TRUE(t.consistent);
  EXPECT_GE(c.mesh.diagnostics.uncertified_flips, 1u);
  auto over_disk = [&](const Eigen::Vector3d& p) { return p.head<2>().norm() < rd; };
  auto distance = [&](const Eigen::Vector3d& p) {
    const double r = p.head<2>().norm();
    return r <= rd ? std::fabs(std::fabs(p.z()) - rho) : std::fabs(std::hypot(r - rd, p.z()) - rho);
  };
  std::size_t through = 0;
  double deepest = 0;
  for (const Triangle& tr : c.mesh.triangles) {
    for (int e = 0; e < 3; ++e) {
      const Eigen::Vector3d p = s.p(tr[e]), q = s.p(tr[(e + 1) % 3]);
      through += over_disk(p) && over_disk(q) && p.z() * q.z() < 0;
    }
    const Eigen::Vector3d a = s.p(tr[0]), b = s.p(tr[1]), d = s.p(tr[2]);
    for (int i = 0; i <= 4; ++i)
      for (int j = 0; i + j <= 4; ++j) deepest = std::max(deepest, distance(a + (b - a) * (i / 4.0) + (d - a) * (j / 4.0)));
  }
  EXPECT_EQ(through, 0u);
  EXPECT_LT(deepest, 0.9 * rho);
}

TEST(SiteFaces, DeterministicForAnyThreadCount) {
  const mt::Sample s = mt::sphere(2500);
  const double h = std::sqrt(4 * std::numbers::pi / 2500.0);
  const auto g = mt::radius_graph(s, 1.6 * h);
  const auto r = mt::regions(g, 3);
  std::vector<std::vector<Triangle>> results;
  for (int threads : {1, 2, 8}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
    const auto adj = lfsrecon::site_adjacency(g, r.sites, r.owner);
    results.push_back(lfsrecon::site_faces(s.view(), s.normals, adj).triangles);
  }
  EXPECT_EQ(results[0], results[1]);
  EXPECT_EQ(results[0], results[2]);
}

TEST(SiteFaces, RejectsBadSizes) {
  const mt::Sample s = mt::planar_disk(0.3, 0.05, 0.0);
  const auto g = mt::radius_graph(s, 0.06);
  const auto r = mt::regions(g, 2);
  const auto adj = lfsrecon::site_adjacency(g, r.sites, r.owner);
  std::vector<float> short_normals(3);
  EXPECT_THROW(lfsrecon::site_faces(s.view(), short_normals, adj), lfsrecon::Error);
  std::vector<std::uint8_t> flags(2);
  EXPECT_THROW(lfsrecon::site_faces(s.view(), s.normals, adj, flags), lfsrecon::Error);
  lfsrecon::SiteFacesOptions bad_slit;
  bad_slit.max_slit_width = 0;
  EXPECT_THROW(lfsrecon::site_faces(s.view(), s.normals, adj, {}, bad_slit), lfsrecon::Error);
  for (const double bad : {-1.0, std::numeric_limits<double>::infinity(), std::numeric_limits<double>::quiet_NaN()}) {
    lfsrecon::SiteFacesOptions bad_hole;
    bad_hole.hole_empty_radius = bad;
    EXPECT_THROW(lfsrecon::site_faces(s.view(), s.normals, adj, {}, bad_hole), lfsrecon::Error) << bad;
    bad_hole = {};
    bad_hole.hole_empty_radius_most_flagged = bad;
    EXPECT_THROW(lfsrecon::site_faces(s.view(), s.normals, adj, {}, bad_hole), lfsrecon::Error) << bad;
  }
  lfsrecon::SiteFacesOptions rule_off;  // 0 is valid: the hole rule is off
  rule_off.hole_empty_radius = 0;
  rule_off.hole_empty_radius_most_flagged = 0;
  EXPECT_NO_THROW(lfsrecon::site_faces(s.view(), s.normals, adj, {}, rule_off));
}

}  // namespace
