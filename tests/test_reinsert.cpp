// Step 7 (reinsertion): every point becomes a vertex, the topology of the site mesh is kept, the
// result is manifold and consistently oriented (or a valid Möbius strip), and a planar sample gives
// a Delaunay triangulation (empty circumcircle on every interior edge).
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <vector>

#include <tbb/global_control.h>

#include "lfsrecon/adjacency/site_adjacency.hpp"
#include "lfsrecon/faces/mesh_ops.hpp"
#include "lfsrecon/faces/site_faces.hpp"
#include "lfsrecon/graph/csr_graph.hpp"
#include "lfsrecon/reinsert/reinsert_points.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"

// ---- test helpers (shared text between the meshing tests; each test builds its own inputs) ----
namespace mt {
using lfsrecon::index_t;
using lfsrecon::Triangle;
using Vec3 = Eigen::Vector3d;

struct Sample {
  std::vector<double> xyz;
  std::vector<float> normals;
  std::size_t size() const { return xyz.size() / 3; }
  lfsrecon::PointView view() const { return lfsrecon::PointView(xyz.data(), size()); }
  Vec3 p(std::size_t i) const { return {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]}; }
  void add(const Vec3& x, Vec3 n) {
    n.normalize();
    for (int c = 0; c < 3; ++c) xyz.push_back(x[c]), normals.push_back(static_cast<float>(n[c]));
  }
};

inline double hash01(std::uint64_t i) { return static_cast<double>(lfsrecon::splitmix64(i) >> 11) * 0x1.0p-53; }

// Hexagonal grid on the plane z = 0 inside a disk of radius r, spacing h, optional jitter.
inline Sample planar_disk(double r, double h, double jitter) {
  Sample s;
  const int m = static_cast<int>(r / h) + 2;
  std::uint64_t id = 0;
  for (int j = -2 * m; j <= 2 * m; ++j)
    for (int i = -2 * m; i <= 2 * m; ++i) {
      double x = (i + 0.5 * (j & 1)) * h, y = j * h * std::sqrt(3.0) / 2;
      x += jitter * h * (hash01(id * 2 + 1) - 0.5);
      y += jitter * h * (hash01(id * 2 + 2) - 0.5);
      ++id;
      if (x * x + y * y <= r * r) s.add({x, y, 0}, {0, 0, 1});
    }
  return s;
}

// Fibonacci sphere (near-uniform), n points, radius 1.
inline Sample sphere(std::size_t n) {
  Sample s;
  const double ga = std::numbers::pi * (3.0 - std::sqrt(5.0));
  for (std::size_t i = 0; i < n; ++i) {
    const double z = 1.0 - (2.0 * static_cast<double>(i) + 1.0) / static_cast<double>(n);
    const double r = std::sqrt(1 - z * z), a = ga * static_cast<double>(i);
    const Vec3 x(r * std::cos(a), r * std::sin(a), z);
    s.add(x, x);
  }
  return s;
}

// Open cylinder, axis z, radius r, height H, hex-like grid of spacing ~h.
inline Sample cylinder(double r, double H, double h) {
  Sample s;
  const int nt = static_cast<int>(std::round(2 * std::numbers::pi * r / h));
  const double dz = h * std::sqrt(3.0) / 2;
  const int nz = static_cast<int>(H / dz) + 1;
  for (int j = 0; j < nz; ++j)
    for (int i = 0; i < nt; ++i) {
      const double a = 2 * std::numbers::pi * (i + 0.5 * (j & 1)) / nt;
      s.add({r * std::cos(a), r * std::sin(a), j * dz}, {std::cos(a), std::sin(a), 0});
    }
  return s;
}

// Möbius strip: centre radius R, half-width w. Rows across the strip at u, alternating offsets.
inline Sample moebius(double R, double w, double h) {
  Sample s;
  const int nu = static_cast<int>(std::round(2 * std::numbers::pi * R / (h * std::sqrt(3.0) / 2)));
  const int nv = static_cast<int>(std::round(2 * w / h));
  for (int i = 0; i < nu; ++i) {
    const double u = 2 * std::numbers::pi * i / nu;
    for (int j = 0; j <= nv; ++j) {
      // Alternate rows shift by half a step; (u + 2 pi, v) = (u, -v) keeps the pattern consistent
      // because nu is rounded to an even count below.
      double v = -w + (j + 0.5 * (i & 1)) * (2 * w / (nv + 0.5));
      const Vec3 x((R + v * std::cos(u / 2)) * std::cos(u), (R + v * std::cos(u / 2)) * std::sin(u), v * std::sin(u / 2));
      const Vec3 du(-(R + v * std::cos(u / 2)) * std::sin(u) - 0.5 * v * std::sin(u / 2) * std::cos(u),
                    (R + v * std::cos(u / 2)) * std::cos(u) - 0.5 * v * std::sin(u / 2) * std::sin(u),
                    0.5 * v * std::cos(u / 2));
      const Vec3 dv(std::cos(u / 2) * std::cos(u), std::cos(u / 2) * std::sin(u), std::sin(u / 2));
      s.add(x, du.cross(dv));
    }
  }
  return s;
}

// Torus: centre radius R, tube r, grid ~h.
inline Sample torus(double R, double r, double h) {
  Sample s;
  const int nb = static_cast<int>(std::round(2 * std::numbers::pi * r / h));
  const int na = static_cast<int>(std::round(2 * std::numbers::pi * R / h));
  for (int i = 0; i < na; ++i)
    for (int j = 0; j < nb; ++j) {
      const double a = 2 * std::numbers::pi * i / na, b = 2 * std::numbers::pi * (j + 0.5 * (i & 1)) / nb;
      const Vec3 c(R * std::cos(a), R * std::sin(a), 0);
      const Vec3 nrm(std::cos(b) * std::cos(a), std::cos(b) * std::sin(a), std::sin(b));
      s.add(c + r * nrm, nrm);
    }
  return s;
}

// Brute-force radius graph.
inline lfsrecon::CsrGraph radius_graph(const Sample& s, double radius) {
  std::vector<std::pair<index_t, index_t>> e;
  const std::size_t n = s.size();
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n; ++j)
      if ((s.p(i) - s.p(j)).squaredNorm() <= radius * radius) e.emplace_back(static_cast<index_t>(i), static_cast<index_t>(j));
  return lfsrecon::make_undirected_csr(n, e);
}

// Greedy k-hop-stable sites in hashed order, and the BFS graph Voronoi (ties: first site reached
// in a site-ordered BFS).
struct Regions {
  std::vector<index_t> sites;
  std::vector<index_t> owner;
  std::vector<std::uint32_t> hop;
};
inline Regions regions(const lfsrecon::CsrGraph& g, unsigned k) {
  const std::size_t n = g.vertex_count();
  std::vector<index_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[i] = static_cast<index_t>(i);
  std::sort(order.begin(), order.end(), [](index_t a, index_t b) { return lfsrecon::splitmix64(a) < lfsrecon::splitmix64(b); });
  std::vector<std::uint32_t> dist(n, UINT32_MAX);
  std::vector<unsigned char> covered(n, 0);
  Regions r;
  for (const index_t v : order) {
    if (covered[v]) continue;
    r.sites.push_back(v);
    std::vector<index_t> frontier{v}, next;
    std::vector<index_t> seen{v};
    dist[v] = 0;
    covered[v] = 1;
    for (unsigned d = 0; d < k; ++d) {
      next.clear();
      for (const index_t x : frontier)
        for (const index_t y : g.neighbours_of(x))
          if (dist[y] == UINT32_MAX) dist[y] = d + 1, next.push_back(y), seen.push_back(y), covered[y] = 1;
      frontier.swap(next);
    }
    for (const index_t x : seen) dist[x] = UINT32_MAX;
  }
  std::sort(r.sites.begin(), r.sites.end());
  r.owner.assign(n, lfsrecon::invalid_index);
  r.hop.assign(n, UINT32_MAX);
  std::vector<index_t> frontier;
  for (const index_t s : r.sites) r.owner[s] = s, r.hop[s] = 0, frontier.push_back(s);
  for (std::uint32_t d = 1; !frontier.empty(); ++d) {
    std::vector<index_t> next;
    for (const index_t x : frontier)
      for (const index_t y : g.neighbours_of(x))
        if (r.hop[y] == UINT32_MAX) r.hop[y] = d, r.owner[y] = r.owner[x], next.push_back(y);
    frontier.swap(next);
  }
  return r;
}

struct Topo {
  std::size_t vertices = 0, edges = 0, faces = 0, boundary_edges = 0, over_edges = 0, non_manifold_vertices = 0;
  std::size_t duplicates = 0, degenerate = 0, loops = 0, components = 0, non_orientable = 0;
  long euler = 0;
  bool consistent = true;  // every interior edge traversed in opposite directions
};
inline Topo topo(const std::vector<Triangle>& tris) {
  Topo t;
  t.faces = tris.size();
  std::vector<std::uint64_t> keys, tk;
  std::vector<std::pair<std::uint64_t, int>> dir;
  std::vector<index_t> verts;
  for (const Triangle& x : tris) {
    if (x[0] == x[1] || x[1] == x[2] || x[0] == x[2]) ++t.degenerate;
    Triangle s = x;
    std::sort(s.begin(), s.end());
    tk.push_back((std::uint64_t{s[0]} << 42) ^ (std::uint64_t{s[1]} << 21) ^ s[2]);
    for (int k = 0; k < 3; ++k) {
      const index_t a = x[k], b = x[(k + 1) % 3];
      const std::uint64_t key = a < b ? (std::uint64_t{a} << 32 | b) : (std::uint64_t{b} << 32 | a);
      keys.push_back(key);
      dir.emplace_back(key, a < b ? 1 : -1);
      verts.push_back(a);
    }
  }
  std::sort(tk.begin(), tk.end());
  for (std::size_t i = 1; i < tk.size(); ++i) t.duplicates += tk[i] == tk[i - 1];
  std::sort(verts.begin(), verts.end());
  t.vertices = static_cast<std::size_t>(std::unique(verts.begin(), verts.end()) - verts.begin());
  std::sort(dir.begin(), dir.end());
  for (std::size_t i = 0; i < dir.size();) {
    std::size_t e = i;
    while (e < dir.size() && dir[e].first == dir[i].first) ++e;
    ++t.edges;
    if (e - i == 1) ++t.boundary_edges;
    if (e - i > 2) ++t.over_edges;
    if (e - i == 2 && dir[i].second == dir[i + 1].second) t.consistent = false;
    i = e;
  }
  t.euler = static_cast<long>(t.vertices) - static_cast<long>(t.edges) + static_cast<long>(t.faces);
  t.non_manifold_vertices = lfsrecon::count_non_manifold_vertices(tris);
  t.loops = lfsrecon::boundary_loops(tris).size();
  std::vector<Triangle> copy = tris;
  const auto rep = lfsrecon::orient_triangles(copy);
  t.components = rep.components;
  t.non_orientable = rep.non_orientable_components;
  return t;
}

inline std::vector<Triangle> triangles_of(const lfsrecon::TriangleMesh& m) {
  std::vector<Triangle> t(m.triangle_count());
  for (std::size_t i = 0; i < t.size(); ++i) t[i] = {m.triangles[3 * i], m.triangles[3 * i + 1], m.triangles[3 * i + 2]};
  return t;
}

// The whole brute-force chain up to step 6.
struct SiteChain {
  lfsrecon::CsrGraph graph;
  Regions reg;
  lfsrecon::SiteAdjacency adj;
  lfsrecon::SiteMesh mesh;
};
inline SiteChain site_chain(const Sample& s, double radius, unsigned k) {
  SiteChain c;
  c.graph = radius_graph(s, radius);
  c.reg = regions(c.graph, k);
  c.adj = lfsrecon::site_adjacency(c.graph, c.reg.sites, c.reg.owner);
  c.mesh = lfsrecon::site_faces(s.view(), s.normals, c.adj);
  return c;
}
}  // namespace mt
// ---- end of test helpers ----

namespace {
using lfsrecon::index_t;
using lfsrecon::Triangle;

struct Full {
  mt::SiteChain chain;
  lfsrecon::ReconstructedMesh out;
  std::vector<Triangle> tris;
};
Full full(const mt::Sample& s, double radius, unsigned k) {
  Full f;
  f.chain = mt::site_chain(s, radius, k);
  f.out = lfsrecon::reinsert_points(s.view(), f.chain.graph, f.chain.reg.owner, f.chain.reg.hop, f.chain.mesh);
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

TEST(Reinsert, PlanarDiskIsDelaunayAndComplete) {
  const mt::Sample s = mt::planar_disk(1.0, 0.05, 0.4);
  const Full f = full(s, 1.6 * 0.05, 3);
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

TEST(Reinsert, RejectsBadSizes) {
  const mt::Sample s = mt::planar_disk(0.3, 0.05, 0.0);
  const auto c = mt::site_chain(s, 0.06, 2);
  std::vector<std::uint32_t> short_hop(c.reg.hop.begin(), c.reg.hop.end() - 1);
  EXPECT_THROW(lfsrecon::reinsert_points(s.view(), c.graph, c.reg.owner, short_hop, c.mesh), lfsrecon::Error);
  lfsrecon::SiteMesh bad = c.mesh;
  bad.triangles.push_back({0, 1, static_cast<index_t>(s.size())});
  EXPECT_THROW(lfsrecon::reinsert_points(s.view(), c.graph, c.reg.owner, c.reg.hop, bad), lfsrecon::Error);
}

}  // namespace
