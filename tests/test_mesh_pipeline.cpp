// End-to-end test of steps 1-7 on analytic samples with the library's own stages (kNN, φ, graph,
// subsample, graph Voronoi) feeding steps 5-7: asserts the output contract of the reconstruction
// issue - vertices are the input points in order, manifold, no degenerate/duplicate triangles,
// orientation, boundary loop count, >= 99.9% of points used, surface -> mesh <= 1 spacing and
// mesh -> surface <= 0.1 spacing (errors in units of the mean nearest-neighbour spacing).
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <numbers>
#include <vector>

#include "lfsrecon/adjacency/site_adjacency.hpp"
#include "lfsrecon/eval/mesh_error.hpp"
#include "lfsrecon/faces/mesh_ops.hpp"
#include "lfsrecon/faces/site_faces.hpp"
#include "lfsrecon/graph/neighbourhood_graph.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/lfs/estimate_lfs.hpp"
#include "lfsrecon/reinsert/reinsert_points.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"
#include "lfsrecon/voronoi/graph_voronoi.hpp"

namespace {
using lfsrecon::index_t;
using lfsrecon::Triangle;
using Vec3 = Eigen::Vector3d;

double hash01(std::uint64_t i) { return static_cast<double>(lfsrecon::splitmix64(i) >> 11) * 0x1.0p-53; }

struct Cloud {
  std::vector<double> xyz;
  std::vector<double> u, v;  // parameters (Möbius only)
  std::size_t size() const { return xyz.size() / 3; }
  lfsrecon::PointView view() const { return lfsrecon::PointView(xyz.data(), size()); }
  Vec3 p(std::size_t i) const { return {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]}; }
  void add(const Vec3& x) { xyz.insert(xyz.end(), {x[0], x[1], x[2]}); }
};

Cloud sphere(std::size_t n) {  // Fibonacci points, jittered tangentially by ~0.25 spacing
  Cloud c;
  const double ga = std::numbers::pi * (3.0 - std::sqrt(5.0)), h = std::sqrt(4 * std::numbers::pi / static_cast<double>(n));
  for (std::size_t i = 0; i < n; ++i) {
    const double z = 1.0 - (2.0 * static_cast<double>(i) + 1.0) / static_cast<double>(n);
    const double r = std::sqrt(1 - z * z), a = ga * static_cast<double>(i);
    Vec3 x(r * std::cos(a), r * std::sin(a), z);
    x += 0.25 * h * Vec3(hash01(3 * i) - 0.5, hash01(3 * i + 1) - 0.5, hash01(3 * i + 2) - 0.5);
    c.add(x.normalized());
  }
  return c;
}

Cloud disk(double h) {  // jittered hexagonal grid in the unit disk, plus the boundary circle
  Cloud c;
  const int m = static_cast<int>(1.0 / h) + 2;
  std::uint64_t id = 0;
  for (int j = -m; j <= m; ++j)
    for (int i = -m - 1; i <= m + 1; ++i) {
      double x = (i + 0.5 * (j & 1)) * h + 0.3 * h * (hash01(2 * id) - 0.5);
      double y = j * h * std::sqrt(3.0) / 2 + 0.3 * h * (hash01(2 * id + 1) - 0.5);
      ++id;
      if (x * x + y * y <= (1 - 0.5 * h) * (1 - 0.5 * h)) c.add({x, y, 0});
    }
  const int nb = static_cast<int>(2 * std::numbers::pi / h);
  for (int i = 0; i < nb; ++i) {
    const double a = 2 * std::numbers::pi * i / nb;
    c.add({std::cos(a), std::sin(a), 0});
  }
  return c;
}

constexpr double kR = 1.0, kW = 0.35;
Vec3 moebius_at(double u, double v) {
  return {(kR + v * std::cos(u / 2)) * std::cos(u), (kR + v * std::cos(u / 2)) * std::sin(u), v * std::sin(u / 2)};
}
Cloud moebius(double h) {  // jittered rows across the strip
  Cloud c;
  const int nu = 2 * static_cast<int>(std::round(std::numbers::pi * kR / (h * std::sqrt(3.0) / 2)));
  const int nv = static_cast<int>(std::round(2 * kW / h));
  std::uint64_t id = 0;
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j <= nv; ++j, ++id) {
      const double du = 2 * std::numbers::pi / nu;
      double u = i * du + 0.25 * du * (hash01(2 * id) - 0.5);
      double v = -kW + (j + 0.5 * (i & 1)) * (2 * kW / (nv + 0.5));
      if (j > 0 && j < nv) v += 0.25 * h * (hash01(2 * id + 1) - 0.5);
      v = std::clamp(v, -kW, kW);
      c.add(moebius_at(u, v));
      c.u.push_back(u);
      c.v.push_back(v);
    }
  return c;
}

// Closest point on the Möbius strip by Gauss-Newton in (u, v) from a start parameter.
double moebius_distance(const Vec3& x, double u, double v) {
  for (int it = 0; it < 20; ++it) {
    const Vec3 X = moebius_at(u, v);
    const Vec3 Xu((-(kR + v * std::cos(u / 2)) * std::sin(u) - 0.5 * v * std::sin(u / 2) * std::cos(u)),
                  ((kR + v * std::cos(u / 2)) * std::cos(u) - 0.5 * v * std::sin(u / 2) * std::sin(u)), 0.5 * v * std::cos(u / 2));
    const Vec3 Xv(std::cos(u / 2) * std::cos(u), std::cos(u / 2) * std::sin(u), std::sin(u / 2));
    const Vec3 r = X - x;
    Eigen::Matrix2d J;
    J << Xu.dot(Xu), Xu.dot(Xv), Xu.dot(Xv), Xv.dot(Xv);
    const Eigen::Vector2d g(Xu.dot(r), Xv.dot(r));
    const Eigen::Vector2d step = J.ldlt().solve(g);
    u -= step[0];
    v = std::clamp(v - step[1], -kW, kW);
  }
  return (moebius_at(u, v) - x).norm();
}

struct PipelineRun {
  lfsrecon::ReconstructedMesh out;
  std::vector<Triangle> tris;
  double spacing = 0;
  lfsrecon::SiteFacesDiagnostics faces;
};

PipelineRun reconstruct(const Cloud& c) {
  PipelineRun r;
  const lfsrecon::PointView pts = c.view();
  const lfsrecon::KnnResult knn = lfsrecon::all_knn(pts, {16, lfsrecon::KnnMethod::kdtree});
  double s = 0;
  for (std::size_t i = 0; i < c.size(); ++i) s += std::sqrt(knn.dist2[i * knn.k]);
  r.spacing = s / static_cast<double>(c.size());
  const lfsrecon::LfsResult lfs = lfsrecon::estimate_lfs(pts, knn);
  const auto graph = lfsrecon::neighbourhood_graph(pts, lfs.phi, &knn);
  const auto prio = lfsrecon::coordinate_priorities(pts);
  lfsrecon::HopStableOptions ho;
  ho.priorities = prio;
  const auto sub = lfsrecon::hop_stable_subsample(graph.graph, ho);
  lfsrecon::GraphVoronoiOptions vo;
  vo.priorities = prio;
  const auto vor = lfsrecon::graph_voronoi(graph.graph, sub.sites, pts, vo);
  const auto adj = lfsrecon::site_adjacency(graph.graph, sub.sites, vor.owner);
  const auto sm = lfsrecon::site_faces(pts, lfs.normals, adj, lfs.is_boundary);
  r.faces = sm.diagnostics;
  r.out = lfsrecon::reinsert_points(pts, graph.graph, vor.owner, vor.hop, sm);
  r.tris.resize(r.out.mesh.triangle_count());
  for (std::size_t i = 0; i < r.tris.size(); ++i)
    r.tris[i] = {r.out.mesh.triangles[3 * i], r.out.mesh.triangles[3 * i + 1], r.out.mesh.triangles[3 * i + 2]};
  return r;
}

struct Topo {
  std::size_t over = 0, boundary = 0, edges = 0, vertices = 0, duplicates = 0, degenerate = 0;
  bool consistent = true;
  long euler = 0;
};
Topo topo(const std::vector<Triangle>& tris) {
  Topo t;
  std::vector<std::pair<std::uint64_t, int>> e;
  std::vector<std::array<index_t, 3>> s;
  std::vector<index_t> v;
  for (const Triangle& x : tris) {
    for (int k = 0; k < 3; ++k) {
      const index_t a = x[k], b = x[(k + 1) % 3];
      e.emplace_back(a < b ? (std::uint64_t{a} << 32 | b) : (std::uint64_t{b} << 32 | a), a < b ? 1 : -1);
      v.push_back(a);
    }
    auto y = x;
    std::sort(y.begin(), y.end());
    t.degenerate += y[0] == y[1] || y[1] == y[2];
    s.push_back(y);
  }
  std::sort(s.begin(), s.end());
  t.duplicates = static_cast<std::size_t>(s.end() - std::unique(s.begin(), s.end()));
  std::sort(v.begin(), v.end());
  t.vertices = static_cast<std::size_t>(std::unique(v.begin(), v.end()) - v.begin());
  std::sort(e.begin(), e.end());
  for (std::size_t i = 0; i < e.size();) {
    std::size_t j = i;
    while (j < e.size() && e[j].first == e[i].first) ++j;
    ++t.edges;
    t.boundary += j - i == 1;
    t.over += j - i > 2;
    if (j - i == 2 && e[i].second == e[i + 1].second) t.consistent = false;
    i = j;
  }
  t.euler = static_cast<long>(t.vertices) - static_cast<long>(t.edges) + static_cast<long>(tris.size());
  return t;
}

void expect_contract(const Cloud& c, const PipelineRun& r, long euler, std::size_t loops, bool orientable) {
  const Topo t = topo(r.tris);
  EXPECT_EQ(r.out.mesh.vertices, c.xyz);
  EXPECT_EQ(t.over, 0u);
  EXPECT_EQ(lfsrecon::count_non_manifold_vertices(r.tris), 0u);
  EXPECT_EQ(t.duplicates, 0u);
  EXPECT_EQ(t.degenerate, 0u);
  EXPECT_EQ(t.euler, euler);
  EXPECT_EQ(r.out.boundary_loops.size(), loops);
  EXPECT_EQ(lfsrecon::boundary_loops(r.tris).size(), loops);
  EXPECT_EQ(r.out.orientable, orientable);
  if (orientable) {
    EXPECT_TRUE(t.consistent);
  }
  EXPECT_GE(static_cast<double>(r.out.used_points), 0.999 * static_cast<double>(c.size()));
}

// Max over barycentric samples of every triangle of dist(x, surface), in spacing units.
double mesh_to_surface(const Cloud& c, const PipelineRun& r, const std::function<double(const Vec3&, index_t)>& dist) {
  double worst = 0;
  for (const Triangle& t : r.tris)
    for (int i = 0; i <= 4; ++i)
      for (int j = 0; i + j <= 4; ++j) {
        const Vec3 x = (i * c.p(t[0]) + j * c.p(t[1]) + (4 - i - j) * c.p(t[2])) / 4.0;
        worst = std::max(worst, dist(x, t[0]));
      }
  return worst / r.spacing;
}

double surface_to_mesh(const PipelineRun& r, const std::vector<Vec3>& samples) {
  const lfsrecon::TriangleBvh bvh(r.out.mesh);
  double worst = 0;
  for (const Vec3& x : samples) worst = std::max(worst, std::sqrt(bvh.closest(x).dist2));
  return worst / r.spacing;
}

TEST(MeshPipeline, Sphere) {
  const Cloud c = sphere(15000);
  const PipelineRun r = reconstruct(c);
  expect_contract(c, r, 2, 0, true);
  EXPECT_LE(mesh_to_surface(c, r, [](const Vec3& x, index_t) { return std::fabs(x.norm() - 1.0); }), 0.1);
  std::vector<Vec3> s;
  for (std::uint64_t i = 0; i < 20000; ++i) {
    const double z = 2 * hash01(1000 + 2 * i) - 1, a = 2 * std::numbers::pi * hash01(1001 + 2 * i);
    s.emplace_back(std::sqrt(1 - z * z) * std::cos(a), std::sqrt(1 - z * z) * std::sin(a), z);
  }
  EXPECT_LE(surface_to_mesh(r, s), 1.0);
}

TEST(MeshPipeline, Disk) {
  const Cloud c = disk(0.017);
  const PipelineRun r = reconstruct(c);
  expect_contract(c, r, 1, 1, true);
  EXPECT_LE(mesh_to_surface(c, r, [](const Vec3& x, index_t) {
              return std::hypot(std::fabs(x[2]), std::max(0.0, std::hypot(x[0], x[1]) - 1.0));
            }), 0.1);
  std::vector<Vec3> s;
  for (std::uint64_t i = 0; i < 20000; ++i) {
    const double rr = i % 4 == 0 ? 1.0 : std::sqrt(hash01(5000 + 2 * i)), a = 2 * std::numbers::pi * hash01(5001 + 2 * i);
    s.emplace_back(rr * std::cos(a), rr * std::sin(a), 0);
  }
  EXPECT_LE(surface_to_mesh(r, s), 1.0);
}

TEST(MeshPipeline, Moebius) {
  const Cloud c = moebius(0.02);
  const PipelineRun r = reconstruct(c);
  expect_contract(c, r, 0, 1, false);
  std::vector<Vec3> s;
  for (std::uint64_t i = 0; i < 20000; ++i) {
    const double u = 2 * std::numbers::pi * hash01(9000 + 2 * i);
    const double v = i % 4 == 0 ? (i % 8 == 0 ? kW : -kW) : kW * (2 * hash01(9001 + 2 * i) - 1);
    s.push_back(moebius_at(u, v));
  }
  EXPECT_LE(surface_to_mesh(r, s), 1.0);
}

// On the Möbius strip (13k points) the mesh -> surface maximum is within 0.1 spacing: 0.0325
// (measured 2026-12-14 03:30, with and without that session's reinsertion change), 0.35 when
// this was first measured (2026-12-13): the final mesh then kept boundary chords of 10-14
// spacings between boundary samples, which on the strip's twisted boundary leave the surface.
TEST(MeshPipeline, MoebiusMeshToSurface) {
  const Cloud c = moebius(0.02);
  const PipelineRun r = reconstruct(c);
  EXPECT_LE(mesh_to_surface(c, r, [&](const Vec3& x, index_t v) { return moebius_distance(x, c.u[v], c.v[v]); }), 0.1);
}

}  // namespace
