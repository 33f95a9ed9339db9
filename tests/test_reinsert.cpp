// Step 7 (reinsertion): every point becomes a vertex, the topology of the site mesh is kept, the
// result is manifold and consistently oriented (or a valid Möbius strip), and a planar sample gives
// a Delaunay triangulation (empty circumcircle on every interior edge).
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <tuple>
#include <vector>

#include <tbb/global_control.h>

#include "lfsrecon/adjacency/site_adjacency.hpp"
#include "lfsrecon/faces/mesh_ops.hpp"
#include "lfsrecon/faces/site_faces.hpp"
#include "lfsrecon/graph/csr_graph.hpp"
#include "lfsrecon/reinsert/reinsert_points.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"

#include "helpers/meshing_fixtures.hpp"
#include "../lib/src/reinsert/insertion_order.hpp"  // internal: the order the reconstruction builds beside the faces stage
// ---- end of test helpers ----

namespace {
using lfsrecon::index_t;
using lfsrecon::Triangle;

struct Full {
  mt::SiteChain chain;
  lfsrecon::ReconstructedMesh out;
  std::vector<Triangle> tris;
};
Full full(const mt::Sample& s, double radius, unsigned k, const lfsrecon::ReinsertOptions& options = {}) {
  Full f;
  f.chain = mt::site_chain(s, radius, k);
  f.out = lfsrecon::reinsert_points(s.view(), f.chain.graph, f.chain.reg.owner, f.chain.reg.hop, f.chain.mesh, options);
  f.tris = mt::triangles_of(f.out.mesh);
  return f;
}

void expect_manifold(const mt::Topo& t) {
  EXPECT_EQ(t.over_edges, 0u);
  EXPECT_EQ(t.non_manifold_vertices, 0u);
  EXPECT_EQ(t.duplicates, 0u);
  EXPECT_EQ(t.degenerate, 0u);
}

// Largest "cot(alpha) + cot(beta) < 0" violation over interior edges, in the plane z = 0.
double worst_delaunay_violation(const mt::Sample& s, const std::vector<Triangle>& tris) {
  std::vector<std::tuple<std::uint64_t, index_t>> he;  // (edge key, opposite vertex)
  for (const Triangle& t : tris)
    for (int k = 0; k < 3; ++k) {
      const index_t a = t[k], b = t[(k + 1) % 3];
      he.emplace_back(a < b ? (std::uint64_t{a} << 32 | b) : (std::uint64_t{b} << 32 | a), t[(k + 2) % 3]);
    }
  std::sort(he.begin(), he.end());
  double worst = 0;
  auto cot = [&](index_t apex, index_t p, index_t q) {
    const Eigen::Vector3d e1 = s.p(p) - s.p(apex), e2 = s.p(q) - s.p(apex);
    return e1.dot(e2) / e1.cross(e2).norm();
  };
  for (std::size_t i = 0; i + 1 < he.size(); ++i) {
    if (std::get<0>(he[i]) != std::get<0>(he[i + 1])) continue;
    const index_t a = static_cast<index_t>(std::get<0>(he[i]) >> 32), b = static_cast<index_t>(std::get<0>(he[i]) & 0xffffffffu);
    const double v = cot(std::get<1>(he[i]), a, b) + cot(std::get<1>(he[i + 1]), a, b);
    worst = std::min(worst, v);
  }
  return worst;
}

void expect_complete_delaunay_disk(const mt::Sample& s, const Full& f) {
  const mt::Topo t = mt::topo(f.tris);
  expect_manifold(t);
  EXPECT_EQ(t.euler, 1);
  EXPECT_EQ(t.loops, 1u);
  EXPECT_EQ(f.out.boundary_loops.size(), 1u);
  EXPECT_TRUE(t.consistent);
  EXPECT_TRUE(f.out.orientable);
  EXPECT_EQ(f.out.used_points, s.size());
  EXPECT_EQ(f.out.mesh.vertex_count(), s.size());
  EXPECT_EQ(f.out.diagnostics.locate_failures, 0u);
  EXPECT_GE(worst_delaunay_violation(s, f.tris), -1e-9);
  // Vertices are the input points in input order.
  EXPECT_EQ(f.out.mesh.vertices, s.xyz);
}

TEST(Reinsert, PlanarDiskIsDelaunayAndComplete) {
  const mt::Sample s = mt::planar_disk(1.0, 0.05, 0.4);
  expect_complete_delaunay_disk(s, full(s, 1.6 * 0.05, 3));
}

TEST(Reinsert, KeepsEulerCharacteristicAndLoops) {
  struct Case {
    mt::Sample s;
    double radius;
    unsigned k;
    long euler;
    std::size_t loops;
  };
  std::vector<Case> cases;
  cases.push_back({mt::sphere(3000), 1.6 * std::sqrt(4 * std::numbers::pi / 3000.0), 3, 2, 0});
  cases.push_back({mt::cylinder(0.5, 1.5, 0.05), 0.08, 3, 0, 2});
  cases.push_back({mt::torus(1.0, 0.35, 0.05), 0.08, 3, 0, 0});
  for (const Case& c : cases) {
    const Full f = full(c.s, c.radius, c.k);
    const mt::Topo before = mt::topo(f.chain.mesh.triangles);
    const mt::Topo t = mt::topo(f.tris);
    expect_manifold(t);
    EXPECT_EQ(before.euler, c.euler);
    EXPECT_EQ(t.euler, before.euler);
    EXPECT_EQ(t.loops, before.loops);
    EXPECT_EQ(t.loops, c.loops);
    EXPECT_EQ(f.out.boundary_loops.size(), c.loops);
    EXPECT_TRUE(t.consistent);
    EXPECT_EQ(f.out.used_points, c.s.size());
  }
}

TEST(Reinsert, SphereHasOnlyShortEdges) {
  // No triangle bridges across the surface: every edge is short compared to the sphere and close
  // to the sample spacing.
  const std::size_t n = 4000;
  const mt::Sample s = mt::sphere(n);
  const double h = std::sqrt(4 * std::numbers::pi / static_cast<double>(n));
  const Full f = full(s, 1.6 * h, 3);
  double longest = 0;
  for (const Triangle& t : f.tris)
    for (int k = 0; k < 3; ++k) longest = std::max(longest, (s.p(t[k]) - s.p(t[(k + 1) % 3])).norm());
  EXPECT_LT(longest, 2.0 * h);
  // Mesh -> surface distance: triangle centroids lie within 0.1 h of the unit sphere.
  double worst = 0;
  for (const Triangle& t : f.tris) worst = std::max(worst, 1.0 - ((s.p(t[0]) + s.p(t[1]) + s.p(t[2])) / 3).norm());
  EXPECT_LT(worst, 0.1 * h);
}

TEST(Reinsert, MoebiusStaysNonOrientableWithOneLoop) {
  const mt::Sample s = mt::moebius(1.0, 0.35, 0.04);
  const Full f = full(s, 1.6 * 0.04, 2);
  const mt::Topo t = mt::topo(f.tris);
  expect_manifold(t);
  EXPECT_EQ(t.euler, 0);
  EXPECT_EQ(t.loops, 1u);
  EXPECT_EQ(f.out.boundary_loops.size(), 1u);
  EXPECT_FALSE(f.out.orientable);
  EXPECT_EQ(t.non_orientable, 1u);
  EXPECT_EQ(f.out.used_points, s.size());
}

TEST(Reinsert, DeterministicForAnyThreadCount) {
  const mt::Sample s = mt::cylinder(0.5, 1.0, 0.05);
  std::vector<std::vector<index_t>> res;
  for (int threads : {1, 2, 8}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
    res.push_back(full(s, 0.08, 3).out.mesh.triangles);
  }
  EXPECT_EQ(res[0], res[1]);
  EXPECT_EQ(res[0], res[2]);
}

// The region-parallel insertion (blocks of `region_points` points, two parallel rounds, the rest
// in order) must give a mesh as valid as the sequential one: same topology, every point used, a
// planar sample still Delaunay, and the same bytes for any thread count. Small blocks, so that
// many points sit at block borders and both rounds defer some.
lfsrecon::ReinsertOptions small_blocks(std::size_t points = 150) {
  lfsrecon::ReinsertOptions o;
  o.region_points = points;
  return o;
}

TEST(ReinsertRegions, PlanarDiskIsDelaunayAndComplete) {
  const mt::Sample s = mt::planar_disk(1.0, 0.05, 0.4);
  const Full f = full(s, 1.6 * 0.05, 3, small_blocks(300));
  const auto& d = f.out.diagnostics;
  EXPECT_GE(d.regions, 4u);
  EXPECT_GT(d.deferred, 0u);
  EXPECT_LT(d.deferred, s.size() * 3 / 4);  // most points went in during the first round
  EXPECT_LE(d.deferred_twice, d.deferred);
  expect_complete_delaunay_disk(s, f);
}

TEST(ReinsertRegions, KeepsTopologyOfClosedAndBoundedShapes) {
  struct Case {
    mt::Sample s;
    double radius;
    long euler;
    std::size_t loops;
    bool orientable;
  };
  std::vector<Case> cases;
  cases.push_back({mt::sphere(3000), 1.6 * std::sqrt(4 * std::numbers::pi / 3000.0), 2, 0, true});
  cases.push_back({mt::cylinder(0.5, 1.5, 0.05), 0.08, 0, 2, true});
  cases.push_back({mt::torus(1.0, 0.35, 0.05), 0.08, 0, 0, true});
  cases.push_back({mt::moebius(1.0, 0.35, 0.04), 1.6 * 0.04, 0, 1, false});
  for (const Case& c : cases) {
    const Full f = full(c.s, c.radius, c.orientable ? 3 : 2, small_blocks());
    EXPECT_GT(f.out.diagnostics.regions, 1u);
    const mt::Topo t = mt::topo(f.tris);
    expect_manifold(t);
    EXPECT_EQ(t.euler, c.euler);
    EXPECT_EQ(t.loops, c.loops);
    EXPECT_EQ(f.out.boundary_loops.size(), c.loops);
    EXPECT_EQ(f.out.orientable, c.orientable);
    EXPECT_EQ(f.out.used_points, c.s.size());
  }
}

// Between one and two block sizes of points to insert the insertion still runs in two blocks (a
// 1e5-point input at the default 65 536); below one block size it is sequential.
TEST(ReinsertRegions, BetweenOneAndTwoBlockSizesCutsInTwo) {
  const mt::Sample s = mt::sphere(3000);
  const double radius = 1.6 * std::sqrt(4 * std::numbers::pi / 3000.0);
  const Full two = full(s, radius, 3, small_blocks(s.size() * 6 / 10));
  EXPECT_EQ(two.out.diagnostics.regions, 2u);
  EXPECT_GT(two.out.diagnostics.deferred, 0u);
  const mt::Topo t = mt::topo(two.tris);
  expect_manifold(t);
  EXPECT_EQ(t.euler, 2);
  EXPECT_EQ(two.out.used_points, s.size());
  EXPECT_EQ(full(s, radius, 3, small_blocks(s.size() + 1)).out.diagnostics.regions, 1u);
}

TEST(ReinsertRegions, DeterministicForAnyThreadCount) {
  const mt::Sample s = mt::torus(1.0, 0.35, 0.05);
  std::vector<std::vector<index_t>> res;
  for (int threads : {1, 2, 8}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
    res.push_back(full(s, 0.08, 3, small_blocks()).out.mesh.triangles);
  }
  EXPECT_EQ(res[0], res[1]);
  EXPECT_EQ(res[0], res[2]);
}

TEST(Reinsert, FlipPassMakesAFanDelaunay) {
  // A fan from one corner of a jittered convex point set is far from Delaunay; the pass repairs it.
  mt::Sample s;
  const int m = 24;
  for (int i = 0; i < m; ++i) {
    const double a = 2 * std::numbers::pi * i / m;
    const double r = 1.0 + 0.2 * (mt::hash01(static_cast<std::uint64_t>(i)) - 0.5);
    s.add({r * std::cos(a), r * std::sin(a), 0}, {0, 0, 1});
  }
  // Make it convex-safe: points on a near-circle; fan triangulation from vertex 0 is valid if the
  // polygon is convex, which holds for this small radial jitter.
  std::vector<Triangle> tris;
  for (int i = 1; i + 1 < m; ++i) tris.push_back({0, static_cast<index_t>(i), static_cast<index_t>(i + 1)});
  ASSERT_LT(worst_delaunay_violation(s, tris), -0.1);
  const std::size_t flips = lfsrecon::delaunay_flip_pass(s.view(), tris);
  EXPECT_GT(flips, 0u);
  EXPECT_GE(worst_delaunay_violation(s, tris), -1e-9);
  const mt::Topo t = mt::topo(tris);
  expect_manifold(t);
  EXPECT_EQ(t.euler, 1);
  EXPECT_TRUE(t.consistent);
}

// A point inserted into a face of a tetrahedron, off its centre: the first Lawson flip around it
// makes the edge to the opposite apex, after which the two other edges opposite the point would
// flip to that same edge - a duplicate edge, three triangles on it. The legalisation answers "is
// (p, w) an edge already" from p's link (the split's three vertices plus each flipped-in apex,
// reinsert_points.cpp) instead of rotating around p: both refusals must come from it and the mesh
// must stay a manifold sphere.
TEST(Reinsert, FlipToAnEdgeOfTheNewPointsLinkIsRefused) {
  for (const double depth : {-0.1, 0.0, 0.05}) {
    mt::Sample s;
    const Eigen::Vector3d a(1, 1, 1), b(1, -1, -1), c(-1, 1, -1), d(-1, -1, 1);
    for (const Eigen::Vector3d& v : {a, b, c, d}) s.add(v, v);
    const Eigen::Vector3d g = (a + b + c) / 3.0;
    s.add(g + depth * g.normalized() + 0.1 * (a - g), g);
    std::vector<std::pair<index_t, index_t>> edges;
    for (index_t i = 0; i < 5; ++i)
      for (index_t j = i + 1; j < 5; ++j) edges.emplace_back(i, j);
    const lfsrecon::CsrGraph graph = lfsrecon::make_undirected_csr(5, edges);
    const std::vector<index_t> owner{0, 1, 2, 3, 0};
    const std::vector<std::uint32_t> hop{0, 0, 0, 0, 1};
    lfsrecon::SiteMesh site;
    site.triangles = {{0, 1, 2}, {0, 3, 1}, {0, 2, 3}, {1, 3, 2}};
    const auto out = lfsrecon::reinsert_points(s.view(), graph, owner, hop, site);
    EXPECT_EQ(out.diagnostics.inserted, 1u);
    EXPECT_EQ(out.diagnostics.flips, 1u);
    EXPECT_EQ(out.diagnostics.flips_refused_existing, 2u);
    const mt::Topo t = mt::topo(mt::triangles_of(out.mesh));
    expect_manifold(t);
    EXPECT_EQ(t.faces, 6u);
    EXPECT_EQ(t.euler, 2);
    EXPECT_TRUE(t.consistent);
  }
}

// The boundary peel reads the local scale (mean interior edge length) of a boundary edge's ends;
// reinsert_points.cpp computes it only for the vertices on the boundary before the peel and, for
// an interior apex, from its star when that apex joins the boundary. Here the peel is redone on
// the unpeeled mesh by the documented rule (long, obtuse at the apex, or folded over both inner
// neighbours) with the scale of every vertex computed up front, in (triangle, slot) order: the
// same triangles must go, the kept ones in the same order.
std::vector<Triangle> reference_peel(const mt::Sample& s, const std::vector<Triangle>& tris, double peel_degrees) {
  const std::size_t nt = tris.size(), n = s.size();
  std::vector<std::array<index_t, 3>> adj(nt, {lfsrecon::invalid_index, lfsrecon::invalid_index, lfsrecon::invalid_index});
  std::vector<std::tuple<std::uint64_t, index_t, int>> he;
  for (std::size_t t = 0; t < nt; ++t)
    for (int k = 0; k < 3; ++k) {
      const index_t a = tris[t][k], b = tris[t][(k + 1) % 3];
      he.emplace_back(a < b ? (std::uint64_t{a} << 32 | b) : (std::uint64_t{b} << 32 | a), static_cast<index_t>(t), k);
    }
  std::sort(he.begin(), he.end());
  for (std::size_t i = 0; i + 1 < he.size(); ++i)
    if (std::get<0>(he[i]) == std::get<0>(he[i + 1])) {
      adj[std::get<1>(he[i])][std::get<2>(he[i])] = std::get<1>(he[i + 1]);
      adj[std::get<1>(he[i + 1])][std::get<2>(he[i + 1])] = std::get<1>(he[i]);
    }
  std::vector<std::uint8_t> on_boundary(n, 0), alive(nt, 1);
  std::vector<double> scale(n, 0.0);
  std::vector<std::uint32_t> cnt(n, 0);
  for (std::size_t t = 0; t < nt; ++t)
    for (int k = 0; k < 3; ++k) {
      const index_t a = tris[t][k], b = tris[t][(k + 1) % 3];
      if (adj[t][k] == lfsrecon::invalid_index) {
        on_boundary[a] = on_boundary[b] = 1;
        continue;
      }
      const double l = (s.p(a) - s.p(b)).norm();
      scale[a] += l, scale[b] += l, ++cnt[a], ++cnt[b];
    }
  for (std::size_t v = 0; v < n; ++v) scale[v] = cnt[v] ? scale[v] / cnt[v] : std::numeric_limits<double>::infinity();
  struct Cand {
    double len2;
    index_t t;
    int k;
    bool operator<(const Cand& o) const { return std::tie(len2, o.t, o.k) < std::tie(o.len2, t, k); }
  };
  std::vector<Cand> heap;
  auto consider = [&](index_t t, int k) {
    heap.push_back({(s.p(tris[t][k]) - s.p(tris[t][(k + 1) % 3])).squaredNorm(), t, k});
    std::push_heap(heap.begin(), heap.end());
  };
  auto slot = [&](index_t t, index_t a, index_t b) {
    for (int k = 0; k < 3; ++k)
      if ((tris[t][k] == a && tris[t][(k + 1) % 3] == b) || (tris[t][k] == b && tris[t][(k + 1) % 3] == a)) return k;
    return -1;
  };
  for (std::size_t t = 0; t < nt; ++t)
    for (int k = 0; k < 3; ++k)
      if (adj[t][k] == lfsrecon::invalid_index) consider(static_cast<index_t>(t), k);
  const double peel_cos = std::cos(peel_degrees * std::numbers::pi / 180.0);
  while (!heap.empty()) {
    std::pop_heap(heap.begin(), heap.end());
    const Cand c = heap.back();
    heap.pop_back();
    const index_t t = c.t;
    const int k = c.k;
    if (!alive[t] || adj[t][k] != lfsrecon::invalid_index) continue;
    if (adj[t][(k + 1) % 3] == lfsrecon::invalid_index || adj[t][(k + 2) % 3] == lfsrecon::invalid_index) continue;
    const index_t x = tris[t][k], y = tris[t][(k + 1) % 3], z = tris[t][(k + 2) % 3];
    if (on_boundary[z]) continue;
    const Eigen::Vector3d ex = s.p(x) - s.p(z), ey = s.p(y) - s.p(z);
    const double cos_z = ex.dot(ey) / std::sqrt(ex.squaredNorm() * ey.squaredNorm());
    const double lim = 2.0 * std::max(scale[x], scale[y]);
    const index_t uyz = adj[t][(k + 1) % 3], uzx = adj[t][(k + 2) % 3];
    // Folded over both inner neighbours: opposite normals where the two traverse the shared edge
    // in opposite directions (consistently oriented there).
    auto normal = [&](index_t f) {
      return (s.p(tris[f][1]) - s.p(tris[f][0])).cross(s.p(tris[f][2]) - s.p(tris[f][0])).eval();
    };
    auto against = [&](index_t u, index_t a, index_t b) {
      const int ku = slot(u, a, b);
      return ku >= 0 && tris[u][ku] != a && normal(t).dot(normal(u)) < 0;
    };
    const bool folded = against(uyz, y, z) && against(uzx, z, x);
    if (!(c.len2 > lim * lim) && !(cos_z < peel_cos) && !folded) continue;
    adj[uyz][slot(uyz, y, z)] = lfsrecon::invalid_index;
    adj[uzx][slot(uzx, z, x)] = lfsrecon::invalid_index;
    alive[t] = 0;
    adj[t] = {lfsrecon::invalid_index, lfsrecon::invalid_index, lfsrecon::invalid_index};
    on_boundary[z] = 1;
    consider(uyz, slot(uyz, y, z));
    consider(uzx, slot(uzx, z, x));
  }
  std::vector<Triangle> kept;
  for (std::size_t t = 0; t < nt; ++t)
    if (alive[t]) kept.push_back(tris[t]);
  return kept;
}

TEST(Reinsert, PeelMatchesAPeelWithEveryScaleComputedFirst) {
  std::size_t peeled = 0;
  struct Case {
    mt::Sample s;
    double radius;
    unsigned k;
  };
  std::vector<Case> cases;
  cases.push_back({mt::planar_disk(1.0, 0.05, 0.4), 1.6 * 0.05, 3});
  cases.push_back({mt::cylinder(0.5, 1.5, 0.05), 0.08, 3});
  cases.push_back({mt::moebius(1.0, 0.35, 0.04), 1.6 * 0.04, 2});
  {
    // An annulus: its inner circle is concave, so the site mesh has chords across the hole that
    // the peel removes by length, and the apexes it exposes are tested in turn.
    const mt::Sample disk = mt::planar_disk(1.0, 0.05, 0.4);
    mt::Sample ring;
    for (std::size_t i = 0; i < disk.size(); ++i)
      if (disk.p(i).norm() > 0.45) ring.add(disk.p(i), Eigen::Vector3d(0, 0, 1));
    cases.push_back({ring, 1.6 * 0.05, 3});
  }
  for (const Case& cs : cases) {
    const mt::Sample& s = cs.s;
    const auto c = mt::site_chain(s, cs.radius, cs.k);
    for (const double degrees : {150.0, 120.0, 179.0}) {
      lfsrecon::ReinsertOptions o = small_blocks(400);
      o.peel_angle_degrees = degrees;
      o.peel_boundary = false;
      const auto unpeeled = lfsrecon::reinsert_points(s.view(), c.graph, c.reg.owner, c.reg.hop, c.mesh, o);
      o.peel_boundary = true;
      const auto out = lfsrecon::reinsert_points(s.view(), c.graph, c.reg.owner, c.reg.hop, c.mesh, o);
      const std::vector<Triangle> before = mt::triangles_of(unpeeled.mesh), after = mt::triangles_of(out.mesh);
      EXPECT_EQ(after, reference_peel(s, before, degrees));
      EXPECT_EQ(before.size() - after.size(), out.diagnostics.peeled);
      peeled += out.diagnostics.peeled;
    }
  }
  EXPECT_GT(peeled, 10u);  // the rule was exercised, cascades included (a peeled apex's edges are candidates)
}

TEST(Reinsert, RejectsBadSizes) {
  const mt::Sample s = mt::planar_disk(0.3, 0.05, 0.0);
  const auto c = mt::site_chain(s, 0.06, 2);
  std::vector<std::uint32_t> short_hop(c.reg.hop.begin(), c.reg.hop.end() - 1);
  EXPECT_THROW(lfsrecon::reinsert_points(s.view(), c.graph, c.reg.owner, short_hop, c.mesh), lfsrecon::Error);
  lfsrecon::SiteMesh bad = c.mesh;
  bad.triangles.push_back({0, 1, static_cast<index_t>(s.size())});
  EXPECT_THROW(lfsrecon::reinsert_points(s.view(), c.graph, c.reg.owner, c.reg.hop, bad), lfsrecon::Error);
}

// The reconstruction builds the insertion order beside the faces stage and hands it over
// (lib/src/reinsert/insertion_order.hpp): that path must give the mesh of the public function, on
// a bounded and a closed shape, with blocks small enough that both parallel rounds defer points.
TEST(ReinsertOrder, GivenOrderGivesTheSameMesh) {
  for (const mt::Sample& s : {mt::cylinder(0.5, 1.0, 0.05), mt::planar_disk(1.0, 0.05, 0.4)}) {
    const auto c = mt::site_chain(s, 0.08, 3);
    const lfsrecon::ReinsertOptions o = small_blocks(200);
    const lfsrecon::ReconstructedMesh a = lfsrecon::reinsert_points(s.view(), c.graph, c.reg.owner, c.reg.hop, c.mesh, o);
    lfsrecon::detail::InsertionOrder order = lfsrecon::detail::insertion_order(s.view(), c.reg.owner, c.reg.hop);
    EXPECT_EQ(order.order.size() + order.unowned.size(), s.size());
    // The key handed in by reconstruct (its seed-0 priorities) gives the same order.
    const std::vector<std::uint64_t> key = lfsrecon::coordinate_priorities(s.view(), 0);
    const lfsrecon::detail::InsertionOrder given = lfsrecon::detail::insertion_order(s.view(), c.reg.owner, c.reg.hop, key);
    EXPECT_EQ(given.order, order.order);
    EXPECT_EQ(given.key, order.key);
    const lfsrecon::ReconstructedMesh b =
        lfsrecon::detail::reinsert_points_in_order(s.view(), c.graph, c.reg.owner, c.reg.hop, c.mesh, o, {}, {}, std::move(order));
    EXPECT_GT(a.diagnostics.deferred, 0u);
    EXPECT_EQ(a.mesh.triangles, b.mesh.triangles);
    EXPECT_EQ(a.boundary_loops, b.boundary_loops);
    EXPECT_EQ(a.diagnostics.inserted, b.diagnostics.inserted);
    EXPECT_EQ(a.used_points, s.size());
  }
}

TEST(ReinsertOrder, RejectsAnOrderOfOtherPoints) {
  const mt::Sample s = mt::planar_disk(0.3, 0.05, 0.0);
  const auto c = mt::site_chain(s, 0.06, 2);
  const mt::Sample other = mt::planar_disk(0.4, 0.05, 0.0);
  const auto co = mt::site_chain(other, 0.06, 2);
  ASSERT_NE(other.size(), s.size());
  EXPECT_THROW((void)lfsrecon::detail::reinsert_points_in_order(s.view(), c.graph, c.reg.owner, c.reg.hop, c.mesh, {}, {}, {},
                                                                 lfsrecon::detail::insertion_order(other.view(), co.reg.owner, co.reg.hop)),
               lfsrecon::Error);
  std::vector<index_t> bad_owner(c.reg.owner.begin(), c.reg.owner.end());
  bad_owner[0] = static_cast<index_t>(s.size());
  EXPECT_THROW((void)lfsrecon::detail::insertion_order(s.view(), bad_owner, c.reg.hop), lfsrecon::Error);
  const std::vector<std::uint64_t> short_key(s.size() - 1, 0);
  EXPECT_THROW((void)lfsrecon::detail::insertion_order(s.view(), c.reg.owner, c.reg.hop, short_key), lfsrecon::Error);
}

}  // namespace
