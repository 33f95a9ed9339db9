// Tests of the evaluator itself: topology of meshes whose answer is known by construction
// (icospheres, parametric grids of torus / cylinder / Moebius strip, hand-made non-manifold
// configurations), point-triangle distance and the BVH against brute force, geometric error
// behaviour (convergence, holes, bridges), points_used and the JSON rendering.
#include <gtest/gtest.h>
#include <unistd.h>
#include <tbb/global_control.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <cmath>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/eval/evaluate.hpp"
#include "lfsrecon/eval/mesh_error.hpp"
#include "lfsrecon/eval/mesh_topology.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"
#include "lfsrecon/sample/surface.hpp"
#include "lfsrecon/sample/surface_mesh.hpp"

namespace {

using lfsrecon::index_t;
using lfsrecon::MeshTopology;
using lfsrecon::TriangleMesh;
using Eigen::Vector3d;

constexpr double kPi = 3.14159265358979323846;

index_t add_vertex(TriangleMesh& m, const Vector3d& p) {
  m.vertices.insert(m.vertices.end(), {p.x(), p.y(), p.z()});
  return static_cast<index_t>(m.vertex_count() - 1);
}
void add_face(TriangleMesh& m, index_t a, index_t b, index_t c) { m.triangles.insert(m.triangles.end(), {a, b, c}); }
Vector3d vert(const TriangleMesh& m, index_t v) { return {m.vertices[3 * v], m.vertices[3 * v + 1], m.vertices[3 * v + 2]}; }

// Icosahedron refined `level` times by edge midpoints, projected on the sphere of radius r.
// Outward-facing triangles.
TriangleMesh icosphere(int level, double r = 1.0) {
  TriangleMesh m;
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  const double base[12][3] = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                              {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  for (const auto& b : base) add_vertex(m, Vector3d(b[0], b[1], b[2]).normalized());
  m.triangles = {0, 11, 5, 0, 5, 1, 0, 1, 7, 0, 7, 10, 0, 10, 11, 1, 5, 9, 5, 11, 4, 11, 10, 2, 10, 7, 6, 7, 1, 8,
                 3, 9, 4, 3, 4, 2, 3, 2, 6, 3, 6, 8, 3, 8, 9, 4, 9, 5, 2, 4, 11, 6, 2, 10, 8, 6, 7, 9, 8, 1};
  for (int l = 0; l < level; ++l) {
    std::map<std::pair<index_t, index_t>, index_t> mid;
    auto midpoint = [&](index_t a, index_t b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      const index_t v = add_vertex(m, (vert(m, a) + vert(m, b)).normalized());
      mid.emplace(key, v);
      return v;
    };
    std::vector<index_t> next;
    for (std::size_t f = 0; f < m.triangle_count(); ++f) {
      const index_t a = m.triangles[3 * f], b = m.triangles[3 * f + 1], c = m.triangles[3 * f + 2];
      const index_t ab = midpoint(a, b), bc = midpoint(b, c), ca = midpoint(c, a);
      next.insert(next.end(), {a, ab, ca, b, bc, ab, c, ca, bc, ab, bc, ca});
    }
    m.triangles = std::move(next);
  }
  for (double& x : m.vertices) x *= r;
  return m;
}

// Grid over (u, v) in [0,1]^2 with nu x nv quads split into two triangles each. wrap_u glues
// u = 1 to u = 0; with `twist` the gluing maps v to 1 - v (Moebius strip). wrap_v glues v.
TriangleMesh grid(int nu, int nv, bool wrap_u, bool wrap_v, bool twist, const std::function<Vector3d(double, double)>& f) {
  TriangleMesh m;
  const int cu = wrap_u ? nu : nu + 1, cv = wrap_v ? nv : nv + 1;
  for (int i = 0; i < cu; ++i)
    for (int j = 0; j < cv; ++j) add_vertex(m, f(static_cast<double>(i) / nu, static_cast<double>(j) / nv));
  auto id = [&](int i, int j) -> index_t {
    if (wrap_u && i == nu) {
      i = 0;
      if (twist) j = nv - j;
    }
    if (wrap_v && j == nv) j = 0;
    return static_cast<index_t>(i * cv + j);
  };
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      add_face(m, id(i, j), id(i + 1, j), id(i + 1, j + 1));
      add_face(m, id(i, j), id(i + 1, j + 1), id(i, j + 1));
    }
  return m;
}

TriangleMesh torus_grid(int nu, int nv, double R = 1.0, double r = 0.3) {
  return grid(nu, nv, true, true, false, [=](double u, double v) {
    const double a = 2 * kPi * u, b = 2 * kPi * v;
    return Vector3d((R + r * std::cos(b)) * std::cos(a), (R + r * std::cos(b)) * std::sin(a), r * std::sin(b));
  });
}
TriangleMesh cylinder_grid(int nu, int nv) {
  return grid(nu, nv, true, false, false, [](double u, double v) {
    return Vector3d(0.5 * std::cos(2 * kPi * u), 0.5 * std::sin(2 * kPi * u), 1.5 * v);
  });
}
TriangleMesh moebius_grid(int nu, int nv) {
  return grid(nu, nv, true, false, true, [](double u, double v) {
    const double a = 2 * kPi * u, s = 0.35 * (2 * v - 1);
    return Vector3d((1 + s * std::cos(a / 2)) * std::cos(a), (1 + s * std::cos(a / 2)) * std::sin(a), s * std::sin(a / 2));
  });
}
TriangleMesh plane_grid(int n) {
  return grid(n, n, false, false, false, [](double u, double v) { return Vector3d(u, v, 0); });
}

void expect_same(const MeshTopology& a, const MeshTopology& b) {
  EXPECT_EQ(a.vertices, b.vertices);
  EXPECT_EQ(a.edges, b.edges);
  EXPECT_EQ(a.non_manifold_edges, b.non_manifold_edges);
  EXPECT_EQ(a.non_manifold_vertices, b.non_manifold_vertices);
  EXPECT_EQ(a.boundary_edges, b.boundary_edges);
  EXPECT_EQ(a.boundary_loops, b.boundary_loops);
  EXPECT_EQ(a.components, b.components);
  EXPECT_EQ(a.euler_characteristic, b.euler_characteristic);
  EXPECT_EQ(a.orientable, b.orientable);
  EXPECT_EQ(a.consistently_oriented, b.consistently_oriented);
  EXPECT_EQ(a.degenerate_faces, b.degenerate_faces);
  EXPECT_EQ(a.duplicate_faces, b.duplicate_faces);
  EXPECT_EQ(a.boundary_curves, b.boundary_curves);
}

// Each closed boundary curve must be a cycle of boundary edges: consecutive vertices joined by an
// edge that lies in exactly one face.
void expect_curves_are_boundary_cycles(const TriangleMesh& m, const MeshTopology& t) {
  std::map<std::pair<index_t, index_t>, int> count;
  for (std::size_t f = 0; f < m.triangle_count(); ++f)
    for (int k = 0; k < 3; ++k) ++count[std::minmax(m.triangles[3 * f + k], m.triangles[3 * f + (k + 1) % 3])];
  std::size_t total = 0;
  for (std::size_t c = 0; c < t.boundary_curves.size(); ++c) {
    const auto& curve = t.boundary_curves[c];
    const std::size_t edges = t.boundary_curve_closed[c] ? curve.size() : curve.size() - 1;
    total += edges;
    for (std::size_t i = 0; i < edges; ++i) EXPECT_EQ(count[std::minmax(curve[i], curve[(i + 1) % curve.size()])], 1);
  }
  EXPECT_EQ(total, t.boundary_edges);
}

// ------------------------------------------------------------------------------------------------
// Topology

TEST(MeshTopology, IcosphereIsAClosedOrientableSphere) {
  for (int level : {0, 1, 3}) {
    const TriangleMesh m = icosphere(level);
    const MeshTopology t = lfsrecon::mesh_topology(m);
    EXPECT_EQ(t.euler_characteristic, 2) << level;
    EXPECT_EQ(t.edges, 3 * m.triangle_count() / 2);
    EXPECT_EQ(t.boundary_edges, 0u);
    EXPECT_EQ(t.boundary_loops, 0u);
    EXPECT_EQ(t.components, 1u);
    EXPECT_TRUE(t.orientable);
    EXPECT_TRUE(t.consistently_oriented);
    EXPECT_EQ(t.non_manifold_edges, 0u);
    EXPECT_EQ(t.non_manifold_vertices, 0u);
    EXPECT_EQ(t.degenerate_faces, 0u);
    EXPECT_EQ(t.duplicate_faces, 0u);
    EXPECT_EQ(t.isolated_vertices, 0u);
  }
}

TEST(MeshTopology, RemovingOneTriangleLeavesOneLoopOfThreeEdges) {
  TriangleMesh m = icosphere(2);
  const std::set<index_t> removed(m.triangles.begin() + 3 * 17, m.triangles.begin() + 3 * 18);
  m.triangles.erase(m.triangles.begin() + 3 * 17, m.triangles.begin() + 3 * 18);
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_EQ(t.boundary_edges, 3u);
  EXPECT_EQ(t.boundary_loops, 1u);
  EXPECT_EQ(t.open_boundary_chains, 0u);
  EXPECT_EQ(t.euler_characteristic, 1);
  ASSERT_EQ(t.boundary_curves.size(), 1u);
  EXPECT_EQ(std::set<index_t>(t.boundary_curves[0].begin(), t.boundary_curves[0].end()), removed);
  EXPECT_TRUE(t.orientable);
  EXPECT_TRUE(t.consistently_oriented);
  EXPECT_EQ(t.non_manifold_vertices, 0u);
  expect_curves_are_boundary_cycles(m, t);
}

TEST(MeshTopology, MoebiusStripIsNonOrientableWithOneLoop) {
  const TriangleMesh m = moebius_grid(40, 6);
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_FALSE(t.orientable);
  EXPECT_FALSE(t.consistently_oriented);
  EXPECT_EQ(t.non_orientable_components, 1u);
  EXPECT_EQ(t.euler_characteristic, 0);
  EXPECT_EQ(t.boundary_loops, 1u);
  EXPECT_EQ(t.boundary_edges, 80u);  // the single boundary runs twice around the centre line
  EXPECT_EQ(t.non_manifold_vertices, 0u);
  EXPECT_EQ(t.non_manifold_edges, 0u);
  EXPECT_EQ(t.components, 1u);
  expect_curves_are_boundary_cycles(m, t);
}

TEST(MeshTopology, TorusGridHasEulerZeroAndNoBoundary) {
  const TriangleMesh m = torus_grid(30, 12);
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_EQ(t.euler_characteristic, 0);
  EXPECT_EQ(t.boundary_edges, 0u);
  EXPECT_EQ(t.boundary_loops, 0u);
  EXPECT_TRUE(t.orientable);
  EXPECT_TRUE(t.consistently_oriented);
  EXPECT_EQ(t.non_manifold_vertices, 0u);
  EXPECT_EQ(t.components, 1u);
}

TEST(MeshTopology, CylinderAndPlaneGrids) {
  const TriangleMesh c = cylinder_grid(24, 5);
  const MeshTopology tc = lfsrecon::mesh_topology(c);
  EXPECT_EQ(tc.boundary_loops, 2u);
  EXPECT_EQ(tc.boundary_edges, 48u);
  EXPECT_EQ(tc.euler_characteristic, 0);
  EXPECT_TRUE(tc.orientable);
  EXPECT_TRUE(tc.consistently_oriented);
  expect_curves_are_boundary_cycles(c, tc);
  for (const auto& curve : tc.boundary_curves) EXPECT_EQ(curve.size(), 24u);

  const TriangleMesh p = plane_grid(10);
  const MeshTopology tp = lfsrecon::mesh_topology(p);
  EXPECT_EQ(tp.boundary_loops, 1u);
  EXPECT_EQ(tp.boundary_edges, 40u);
  EXPECT_EQ(tp.euler_characteristic, 1);
  EXPECT_EQ(tp.non_manifold_vertices, 0u);
  expect_curves_are_boundary_cycles(p, tp);
}

TEST(MeshTopology, TwoTetrahedraSharingAVertex) {
  TriangleMesh m;
  const index_t o = add_vertex(m, {0, 0, 0});
  const index_t a = add_vertex(m, {1, 0, 0}), b = add_vertex(m, {0, 1, 0}), c = add_vertex(m, {0, 0, 1});
  const index_t d = add_vertex(m, {-1, 0, 0}), e = add_vertex(m, {0, -1, 0}), f = add_vertex(m, {0, 0, -1});
  // Consistently oriented closed tetrahedra o-a-b-c and o-d-e-f.
  for (auto [p, q, r, s] : {std::array<index_t, 4>{o, a, b, c}, std::array<index_t, 4>{o, d, e, f}}) {
    add_face(m, p, r, q);
    add_face(m, p, q, s);
    add_face(m, p, s, r);
    add_face(m, q, r, s);
  }
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_EQ(t.non_manifold_vertices, 1u);
  EXPECT_EQ(t.non_manifold_edges, 0u);
  EXPECT_EQ(t.components, 1u);
  EXPECT_EQ(t.boundary_edges, 0u);
  EXPECT_EQ(t.euler_characteristic, 3);  // 7 - 12 + 8
  EXPECT_TRUE(t.orientable);
  EXPECT_TRUE(t.consistently_oriented);
}

TEST(MeshTopology, ThreeTrianglesOnOneEdge) {
  TriangleMesh m;
  const index_t a = add_vertex(m, {0, 0, 0}), b = add_vertex(m, {1, 0, 0});
  for (int k = 0; k < 3; ++k) {
    const double ang = 2 * kPi * k / 3;
    add_face(m, a, b, add_vertex(m, {0.5, std::cos(ang), std::sin(ang)}));
  }
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_EQ(t.non_manifold_edges, 1u);
  EXPECT_EQ(t.non_manifold_vertices, 2u);
  EXPECT_EQ(t.boundary_edges, 6u);
  EXPECT_EQ(t.edges, 7u);
  EXPECT_FALSE(t.orientable);
  EXPECT_FALSE(t.consistently_oriented);
  EXPECT_EQ(t.euler_characteristic, 1);  // 5 - 7 + 3
  // Six boundary edges with two odd-degree vertices: curves exist, cover all boundary edges.
  expect_curves_are_boundary_cycles(m, t);
  EXPECT_GE(t.open_boundary_chains, 1u);
}

TEST(MeshTopology, BowtieOfTwoTrianglesGivesTwoLoops) {
  TriangleMesh m;
  const index_t o = add_vertex(m, {0, 0, 0});
  add_face(m, o, add_vertex(m, {1, 0, 0}), add_vertex(m, {1, 1, 0}));
  add_face(m, o, add_vertex(m, {-1, 0, 0}), add_vertex(m, {-1, -1, 0}));
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_EQ(t.non_manifold_vertices, 1u);
  EXPECT_EQ(t.boundary_loops, 2u);
  EXPECT_EQ(t.open_boundary_chains, 0u);
  EXPECT_EQ(t.components, 1u);
  for (const auto& curve : t.boundary_curves) EXPECT_EQ(curve.size(), 3u);
  expect_curves_are_boundary_cycles(m, t);
}

TEST(MeshTopology, TwoDisksTouchingAtABoundaryVertexOfGrids) {
  // Two plane grids glued at one corner: a non-manifold boundary vertex joining two loops.
  TriangleMesh m = plane_grid(4);
  const TriangleMesh q = grid(4, 4, false, false, false, [](double u, double v) { return Vector3d(-u, -v, 0.5 * u); });
  const index_t shift = static_cast<index_t>(m.vertex_count());
  m.vertices.insert(m.vertices.end(), q.vertices.begin(), q.vertices.end());
  for (index_t v : q.triangles) m.triangles.push_back(v == 0 ? 0 : v + shift);  // corner 0 shared
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_EQ(t.non_manifold_vertices, 1u);
  EXPECT_EQ(t.boundary_loops, 2u);
  EXPECT_EQ(t.components, 1u);
  EXPECT_EQ(t.isolated_vertices, 1u);  // q's own copy of the corner is unused
  expect_curves_are_boundary_cycles(m, t);
  for (const auto& curve : t.boundary_curves) EXPECT_EQ(curve.size(), 16u);
}

TEST(MeshTopology, DuplicateAndDegenerateFaces) {
  TriangleMesh m = icosphere(1);
  const std::size_t f0 = m.triangle_count();
  add_face(m, m.triangles[5], m.triangles[3], m.triangles[4]);  // face 1 again, rotated+flipped
  add_face(m, 0, 0, 1);                                         // repeated index
  const index_t p = add_vertex(m, {3, 0, 0}), q = add_vertex(m, {4, 0, 0}), r = add_vertex(m, {5, 0, 0});
  add_face(m, p, q, r);  // collinear: zero area
  const index_t s = add_vertex(m, {3, 3, 3});
  add_face(m, s, s, s);  // only repeated-index use: s stays isolated
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_EQ(t.faces, f0 + 4);
  EXPECT_EQ(t.duplicate_faces, 1u);
  EXPECT_EQ(t.degenerate_faces, 3u);
  EXPECT_EQ(t.isolated_vertices, 1u);
  EXPECT_EQ(t.components, 2u);
  // Two copies of one face of a closed surface: each of its three edges carries three faces.
  EXPECT_EQ(t.non_manifold_edges, 3u);

  // Near-degenerate but valid: a thin triangle well above the 1e-12 threshold is not degenerate.
  TriangleMesh thin;
  add_face(thin, add_vertex(thin, {0, 0, 0}), add_vertex(thin, {1, 0, 0}), add_vertex(thin, {0.5, 1e-9, 0}));
  EXPECT_EQ(lfsrecon::mesh_topology(thin).degenerate_faces, 0u);
  TriangleMesh flat;
  add_face(flat, add_vertex(flat, {0, 0, 0}), add_vertex(flat, {1, 0, 0}), add_vertex(flat, {0.5, 1e-14, 0}));
  EXPECT_EQ(lfsrecon::mesh_topology(flat).degenerate_faces, 1u);
}

TEST(MeshTopology, FlippedFaceIsOrientableButInconsistent) {
  TriangleMesh m = icosphere(2);
  std::swap(m.triangles[3 * 7 + 1], m.triangles[3 * 7 + 2]);
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_TRUE(t.orientable);
  EXPECT_FALSE(t.consistently_oriented);
  EXPECT_EQ(t.euler_characteristic, 2);
  EXPECT_EQ(t.boundary_edges, 0u);
}

TEST(MeshTopology, ComponentsAndIsolatedVertices) {
  TriangleMesh m = icosphere(1);
  const TriangleMesh b = torus_grid(16, 8);
  const TriangleMesh c = moebius_grid(20, 3);
  for (const TriangleMesh* x : {&b, &c}) {
    const index_t shift = static_cast<index_t>(m.vertex_count());
    m.vertices.insert(m.vertices.end(), x->vertices.begin(), x->vertices.end());
    for (index_t v : x->triangles) m.triangles.push_back(v + shift);
  }
  add_vertex(m, {9, 9, 9});
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_EQ(t.components, 3u);
  EXPECT_EQ(t.isolated_vertices, 1u);
  EXPECT_EQ(t.vertices, m.vertex_count());
  EXPECT_EQ(t.euler_characteristic, 2);  // 2 + 0 + 0
  EXPECT_EQ(t.boundary_loops, 1u);
  EXPECT_FALSE(t.orientable);
  EXPECT_EQ(t.non_orientable_components, 1u);
}

TEST(MeshTopology, EmptyAndInvalidMeshes) {
  const MeshTopology t = lfsrecon::mesh_topology(TriangleMesh{});
  EXPECT_EQ(t.components, 0u);
  EXPECT_EQ(t.euler_characteristic, 0);
  EXPECT_TRUE(t.orientable);
  TriangleMesh bad = icosphere(0);
  bad.triangles[7] = 12;
  try {
    (void)lfsrecon::mesh_topology(bad);
    FAIL() << "expected an exception";
  } catch (const lfsrecon::Error& e) {
    EXPECT_EQ(e.code(), lfsrecon::ErrorCode::invalid_argument);
    EXPECT_NE(std::string(e.what()).find("triangle 2"), std::string::npos) << e.what();
  }
}

TEST(MeshTopology, SameResultForAnyThreadCount) {
  TriangleMesh m = moebius_grid(60, 8);
  const TriangleMesh s = icosphere(3);
  const index_t shift = static_cast<index_t>(m.vertex_count());
  m.vertices.insert(m.vertices.end(), s.vertices.begin(), s.vertices.end());
  for (std::size_t i = 0; i < s.triangles.size(); ++i)
    if (i / 3 % 11 != 0) m.triangles.push_back(s.triangles[i] + shift);  // many holes
  const MeshTopology ref = lfsrecon::run_with_threads(1, [&] { return lfsrecon::mesh_topology(m); });
  for (int threads : {2, 8}) expect_same(ref, lfsrecon::run_with_threads(threads, [&] { return lfsrecon::mesh_topology(m); }));
  EXPECT_GT(ref.boundary_loops, 10u);
  expect_curves_are_boundary_cycles(m, ref);
}

// ------------------------------------------------------------------------------------------------
// Distances

// Region of the closest point on abc: 0 = corner, 1 = edge interior, 2 = face interior.
int region(const Vector3d& q, const Vector3d& a, const Vector3d& b, const Vector3d& c) {
  const Vector3d n = (b - a).cross(c - a);
  const double area = n.squaredNorm();
  const double wa = (b - q).cross(c - q).dot(n) / area, wb = (c - q).cross(a - q).dot(n) / area;
  const double wc = 1 - wa - wb;
  const double eps = 1e-9;
  const int zeros = (std::abs(wa) < eps) + (std::abs(wb) < eps) + (std::abs(wc) < eps);
  return zeros >= 2 ? 0 : (zeros == 1 ? 1 : 2);
}

TEST(PointTriangleDistance, MatchesDenseSamplingInAllRegions) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int seen[3] = {0, 0, 0};
  const int n = 120;  // samples per triangle side of the brute-force grid
  for (int trial = 0; trial < 300; ++trial) {
    const Vector3d a(u(rng), u(rng), u(rng)), b(u(rng), u(rng), u(rng)), c(u(rng), u(rng), u(rng));
    const Vector3d p = Vector3d(u(rng), u(rng), u(rng)) * (trial % 3 == 0 ? 3.0 : 1.2);
    Vector3d q;
    const double d2 = lfsrecon::point_triangle_distance2(p, a, b, c, &q);
    EXPECT_NEAR(d2, (q - p).squaredNorm(), 1e-12);
    // q lies in the triangle: non-negative barycentrics, in the plane.
    const Vector3d nrm = (b - a).cross(c - a);
    EXPECT_NEAR((q - a).dot(nrm.normalized()), 0.0, 1e-9);
    double best = std::numeric_limits<double>::infinity();
    for (int i = 0; i <= n; ++i)
      for (int j = 0; i + j <= n; ++j) {
        const Vector3d s = a + (b - a) * (static_cast<double>(i) / n) + (c - a) * (static_cast<double>(j) / n);
        best = std::min(best, (s - p).squaredNorm());
      }
    const double diam = std::max({(b - a).norm(), (c - a).norm(), (c - b).norm()});
    // The exact distance is never above the sampled one, and within one grid cell of it.
    EXPECT_LE(std::sqrt(d2), std::sqrt(best) + 1e-12);
    EXPECT_GE(std::sqrt(d2), std::sqrt(best) - diam / n - 1e-12);
    ++seen[region(q, a, b, c)];
  }
  EXPECT_GT(seen[0], 10);
  EXPECT_GT(seen[1], 10);
  EXPECT_GT(seen[2], 10);
}

TEST(PointTriangleDistance, DegenerateTriangles) {
  const Vector3d p(0.3, 2.0, 0.0);
  // Collinear: the segment from (0,0,0) to (2,0,0); nearest point (0.3, 0, 0).
  EXPECT_NEAR(lfsrecon::point_triangle_distance2(p, {0, 0, 0}, {1, 0, 0}, {2, 0, 0}), 4.0, 1e-12);
  EXPECT_NEAR(lfsrecon::point_triangle_distance2(p, {2, 0, 0}, {0, 0, 0}, {1, 0, 0}), 4.0, 1e-12);
  // Two coincident corners: a segment.
  EXPECT_NEAR(lfsrecon::point_triangle_distance2(p, {0, 0, 0}, {0, 0, 0}, {1, 0, 0}), 4.0, 1e-12);
  // A point.
  EXPECT_NEAR(lfsrecon::point_triangle_distance2(p, {1, 1, 1}, {1, 1, 1}, {1, 1, 1}), 0.49 + 1 + 1, 1e-12);
}

TEST(TriangleBvh, EqualsBruteForceAndIsThreadIndependent) {
  TriangleMesh m = torus_grid(40, 16);
  // Add a few long, thin and degenerate triangles so boxes overlap heavily.
  add_face(m, 0, 300, 600);
  add_face(m, 5, 5, 77);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.6, 1.6);
  std::vector<double> pts;
  for (int i = 0; i < 1500; ++i) pts.insert(pts.end(), {u(rng), u(rng), 0.6 * u(rng)});
  // Exact hits on vertices too.
  pts.insert(pts.end(), m.vertices.begin(), m.vertices.begin() + 300);
  const std::size_t n = pts.size() / 3;
  const lfsrecon::TriangleBvh bvh(m);
  EXPECT_EQ(bvh.triangle_count(), m.triangle_count());
  for (std::size_t i = 0; i < n; ++i) {
    const Vector3d p(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]);
    double best = std::numeric_limits<double>::infinity();
    index_t arg = lfsrecon::invalid_index;
    for (std::size_t f = 0; f < m.triangle_count(); ++f) {
      const double d2 = lfsrecon::point_triangle_distance2(p, vert(m, m.triangles[3 * f]), vert(m, m.triangles[3 * f + 1]),
                                                           vert(m, m.triangles[3 * f + 2]));
      if (d2 < best) { best = d2; arg = static_cast<index_t>(f); }
    }
    const auto hit = bvh.closest(p);
    ASSERT_EQ(hit.dist2, best) << i;
    ASSERT_EQ(hit.triangle, arg) << i;
  }
  const lfsrecon::PointView view(pts.data(), n);
  const auto d1 = lfsrecon::run_with_threads(1, [&] { return bvh.distances(view); });
  const auto d8 = lfsrecon::run_with_threads(8, [&] { return bvh.distances(view); });
  EXPECT_EQ(d1, d8);
  EXPECT_TRUE(std::isinf(lfsrecon::TriangleBvh(TriangleMesh{}).closest({0, 0, 0}).dist2));
}

TEST(ErrorStats, MaxPercentileMean) {
  std::vector<double> v;
  for (int i = 1; i <= 200; ++i) v.push_back(i);
  std::reverse(v.begin(), v.end());
  const auto s = lfsrecon::error_stats(v);
  EXPECT_EQ(s.max, 200);
  EXPECT_EQ(s.p99, 198);  // nearest rank: ceil(0.99 * 200) = 198th value
  EXPECT_DOUBLE_EQ(s.mean, 100.5);
  EXPECT_TRUE(std::isnan(lfsrecon::error_stats({}).max));
}

TEST(MeshSampling, BarycentricAndUniformSamplesLieOnTheMesh) {
  const TriangleMesh m = icosphere(2);
  const auto bary = lfsrecon::sample_mesh_barycentric(m, 2);
  EXPECT_EQ(bary.size() / 3, m.vertex_count() + 4 * m.triangle_count());
  const auto bary3 = lfsrecon::sample_mesh_barycentric(m, 3);
  EXPECT_EQ(bary3.size() / 3, m.vertex_count() + 7 * m.triangle_count());
  const lfsrecon::TriangleBvh bvh(m);
  for (const auto* s : {&bary, &bary3}) {
    const auto d = bvh.distances(lfsrecon::PointView(s->data(), s->size() / 3));
    EXPECT_LT(*std::max_element(d.begin(), d.end()), 1e-12);
  }
  const auto uni = lfsrecon::sample_mesh_uniform(m, 5000, 3);
  ASSERT_EQ(uni.size(), 15000u);
  const auto d = bvh.distances(lfsrecon::PointView(uni.data(), 5000));
  EXPECT_LT(*std::max_element(d.begin(), d.end()), 1e-12);
  // Area-uniform: the two hemispheres z > 0 and z < 0 get about half each.
  int up = 0;
  for (std::size_t i = 0; i < 5000; ++i) up += uni[3 * i + 2] > 0;
  EXPECT_NEAR(up, 2500, 150);
  EXPECT_EQ(uni, lfsrecon::run_with_threads(1, [&] { return lfsrecon::sample_mesh_uniform(m, 5000, 3); }));
  EXPECT_NE(uni, lfsrecon::sample_mesh_uniform(m, 5000, 4));
}

TEST(MeshSampling, MeanNearestNeighbourSpacingOfALattice) {
  std::vector<double> pts;
  for (int i = 0; i < 20; ++i)
    for (int j = 0; j < 20; ++j) pts.insert(pts.end(), {0.1 * i, 0.1 * j, 0.0});
  EXPECT_NEAR(lfsrecon::mean_nn_spacing(lfsrecon::PointView(pts.data(), 400)), 0.1, 1e-12);
  EXPECT_TRUE(std::isnan(lfsrecon::mean_nn_spacing(lfsrecon::PointView(pts.data(), 1))));
}

// ------------------------------------------------------------------------------------------------
// evaluate_mesh against a reference mesh

lfsrecon::EvalOptions mesh_reference(const TriangleMesh& ref, const std::vector<double>& points) {
  lfsrecon::EvalOptions o;
  o.reference_mesh = &ref;
  o.points = lfsrecon::PointView(points.data(), points.size() / 3);
  return o;
}

TEST(EvaluateMesh, IcosphereErrorAgainstFineSphereDecreasesWithResolution) {
  const TriangleMesh ref = icosphere(6);
  std::vector<double> prev_ms, prev_sm;
  double last_ms = 1e9, last_sm = 1e9;
  for (int level : {2, 3, 4}) {
    const TriangleMesh m = icosphere(level);
    lfsrecon::EvalOptions o = mesh_reference(ref, m.vertices);
    o.spacing = 1.0;  // absolute units, so levels compare directly
    const auto e = lfsrecon::evaluate_mesh(m, o);
    ASSERT_TRUE(e.mesh_to_surface && e.surface_to_mesh);
    // A chord of length h sags by about h^2 / 8 below the unit sphere.
    EXPECT_LT(e.mesh_to_surface->max, 0.05) << level;
    EXPECT_LT(e.mesh_to_surface->max, last_ms * 0.5) << level;
    EXPECT_LT(e.surface_to_mesh->max, last_sm * 0.5) << level;
    EXPECT_LE(e.mesh_to_surface->mean, e.mesh_to_surface->p99);
    EXPECT_LE(e.mesh_to_surface->p99, e.mesh_to_surface->max);
    last_ms = e.mesh_to_surface->max;
    last_sm = e.surface_to_mesh->max;
    EXPECT_DOUBLE_EQ(*e.points_used, 1.0);
  }
}

TEST(EvaluateMesh, HoleShowsInSurfaceToMeshOnly) {
  const TriangleMesh full = icosphere(4);
  TriangleMesh holed = full;
  holed.triangles.clear();
  for (std::size_t f = 0; f < full.triangle_count(); ++f) {
    const Vector3d c = (vert(full, full.triangles[3 * f]) + vert(full, full.triangles[3 * f + 1]) + vert(full, full.triangles[3 * f + 2])) / 3;
    if (c.z() < 0.9) holed.triangles.insert(holed.triangles.end(), full.triangles.begin() + 3 * f, full.triangles.begin() + 3 * f + 3);
  }
  const auto e_full = lfsrecon::evaluate_mesh(full, mesh_reference(full, full.vertices));
  const auto e_hole = lfsrecon::evaluate_mesh(holed, mesh_reference(full, full.vertices));
  EXPECT_EQ(e_hole.topology.boundary_loops, 1u);
  EXPECT_LT(e_full.surface_to_mesh->max, 1e-9);
  EXPECT_LT(e_full.mesh_to_surface->max, 1e-9);
  // The cap z > 0.9 has radius ~0.44 while the spacing is ~0.06: several spacings.
  EXPECT_GT(e_hole.surface_to_mesh->max, 3.0);
  EXPECT_LT(e_hole.mesh_to_surface->max, 1e-9);
  EXPECT_GT(e_full.spacing, 0.03);
  EXPECT_LT(e_full.spacing, 0.1);
}

TEST(EvaluateMesh, BridgingTriangleShowsInMeshToSurfaceOnly) {
  const TriangleMesh ref = icosphere(4);
  TriangleMesh bridged = ref;
  // Vertices 0 and 3 of the icosahedron are antipodal; the triangle cuts through the inside.
  add_face(bridged, 0, 3, 5);
  const auto e = lfsrecon::evaluate_mesh(bridged, mesh_reference(ref, ref.vertices));
  EXPECT_GT(e.mesh_to_surface->max, 5.0);
  EXPECT_LT(e.surface_to_mesh->max, 1e-9);
}

TEST(EvaluateMesh, DeterministicAcrossThreadCounts) {
  const TriangleMesh ref = icosphere(4);
  const TriangleMesh m = icosphere(3);
  const auto o = mesh_reference(ref, ref.vertices);
  const std::string j1 = lfsrecon::run_with_threads(1, [&] { return lfsrecon::to_json(lfsrecon::evaluate_mesh(m, o)); });
  const std::string j2 = lfsrecon::run_with_threads(2, [&] { return lfsrecon::to_json(lfsrecon::evaluate_mesh(m, o)); });
  const std::string j8 = lfsrecon::run_with_threads(8, [&] { return lfsrecon::to_json(lfsrecon::evaluate_mesh(m, o)); });
  EXPECT_EQ(j1, j2);
  EXPECT_EQ(j1, j8);
}

TEST(EvaluateMesh, InvalidOptions) {
  const TriangleMesh m = icosphere(1);
  lfsrecon::EvalOptions o;
  o.reference_mesh = &m;
  EXPECT_THROW((void)lfsrecon::evaluate_mesh(m, o), lfsrecon::Error);  // no unit: no points, no spacing
  o.spacing = 0.1;
  EXPECT_NO_THROW((void)lfsrecon::evaluate_mesh(m, o));
  o.shape = lfsrecon::ShapeParams{};
  EXPECT_THROW((void)lfsrecon::evaluate_mesh(m, o), lfsrecon::Error);  // both references
}

// ------------------------------------------------------------------------------------------------
// points_used and JSON

TEST(PointsUsed, ExactAndFloatRoundTripMatching) {
  TriangleMesh m;
  add_face(m, add_vertex(m, {0.1, 0.2, 0.3}), add_vertex(m, {-0.0, 1.0, 2.0}),
           add_vertex(m, {static_cast<double>(0.7f), static_cast<double>(0.8f), static_cast<double>(0.9f)}));
  // Doubles: exact, signed zero, a near miss, a float-stored vertex seen as the original double.
  const std::vector<double> d = {0.1, 0.2, 0.3,  0.0, 1.0, 2.0,  0.1, 0.2, 0.30000000000000004,
                                 0.7, 0.8, 0.9,  0.1, 0.2, 0.3,  5, 5, 5};
  EXPECT_EQ(lfsrecon::count_points_used(m, lfsrecon::PointView(d.data(), 6)), 4u);
  // Float input: 0.1f widened differs from the vertex 0.1, but the input side went through float
  // and the vertex rounds to the same floats: a tolerated round trip. 0.91f matches nothing.
  const std::vector<float> f = {0.1f, 0.2f, 0.3f, 0.7f, 0.8f, 0.9f, 0.7f, 0.8f, 0.91f};
  EXPECT_EQ(lfsrecon::count_points_used(m, lfsrecon::PointView(f.data(), 3)), 2u);

  lfsrecon::EvalOptions o;
  o.points = lfsrecon::PointView(d.data(), 6);
  const auto e = lfsrecon::evaluate_mesh(m, o);
  ASSERT_TRUE(e.points_used.has_value());
  EXPECT_DOUBLE_EQ(*e.points_used, 4.0 / 6.0);
  EXPECT_FALSE(lfsrecon::evaluate_mesh(m, lfsrecon::EvalOptions{}).points_used.has_value());
}

TEST(ToJson, ExactKeysNullsAndValues) {
  const TriangleMesh ref = icosphere(3);
  TriangleMesh m = ref;
  m.triangles.resize(m.triangles.size() - 3);
  const auto with_ref = nlohmann::json::parse(lfsrecon::to_json(lfsrecon::evaluate_mesh(m, mesh_reference(ref, ref.vertices))));
  const std::set<std::string> expected = {"vertices", "faces", "edges", "non_manifold_edges", "non_manifold_vertices",
                                          "boundary_edges", "boundary_loops", "components", "euler_characteristic",
                                          "orientable", "degenerate_faces", "duplicate_faces", "points_used",
                                          "mesh_to_surface", "surface_to_mesh", "folded_faces"};
  std::set<std::string> keys;
  for (const auto& [k, v] : with_ref.items()) keys.insert(k);
  EXPECT_EQ(keys, expected);
  EXPECT_EQ(with_ref["faces"].get<std::size_t>(), m.triangle_count());
  EXPECT_EQ(with_ref["euler_characteristic"].get<int>(), 1);
  EXPECT_EQ(with_ref["boundary_loops"].get<int>(), 1);
  EXPECT_EQ(with_ref["orientable"].get<bool>(), true);
  EXPECT_DOUBLE_EQ(with_ref["points_used"].get<double>(), 1.0);
  for (const char* side : {"mesh_to_surface", "surface_to_mesh"}) {
    ASSERT_TRUE(with_ref[side].is_object());
    EXPECT_EQ(with_ref[side].size(), 3u);
    for (const char* s : {"max", "p99", "mean"}) EXPECT_TRUE(with_ref[side][s].is_number()) << side << s;
  }
  const auto bare = nlohmann::json::parse(lfsrecon::to_json(lfsrecon::evaluate_mesh(m, lfsrecon::EvalOptions{})));
  EXPECT_TRUE(bare["points_used"].is_null());
  EXPECT_TRUE(bare["mesh_to_surface"].is_null());
  EXPECT_TRUE(bare["surface_to_mesh"].is_null());
  EXPECT_TRUE(bare["folded_faces"].is_null());
  // Round trip of a double at full precision, and non-finite -> null.
  lfsrecon::MeshEvaluation ev;
  ev.points_used = 0.1;
  ev.mesh_to_surface = lfsrecon::ErrorStats{std::numeric_limits<double>::infinity(), 1.0 / 3.0, std::nan(""), 1};
  const auto j = nlohmann::json::parse(lfsrecon::to_json(ev));
  EXPECT_EQ(j["points_used"].get<double>(), 0.1);
  EXPECT_TRUE(j["mesh_to_surface"]["max"].is_null());
  EXPECT_EQ(j["mesh_to_surface"]["p99"].get<double>(), 1.0 / 3.0);
  EXPECT_TRUE(j["mesh_to_surface"]["mean"].is_null());
}

// ------------------------------------------------------------------------------------------------
// Against the analytic shapes of lfsrecon/sample

lfsrecon::ShapeParams shape_of(lfsrecon::Shape s) {
  lfsrecon::ShapeParams p;
  p.shape = s;
  return lfsrecon::normalized(p);
}

TEST(EvaluateAnalytic, IcosphereAgainstAnalyticSphereConverges) {
  double last_ms = std::numeric_limits<double>::infinity(), last_sm = last_ms;
  for (int level : {2, 3, 4}) {
    const TriangleMesh m = icosphere(level);
    lfsrecon::EvalOptions o;
    o.shape = shape_of(lfsrecon::Shape::sphere);
    o.points = lfsrecon::PointView(m.vertices.data(), m.vertex_count());
    const auto e = lfsrecon::evaluate_mesh(m, o);
    ASSERT_TRUE(e.mesh_to_surface && e.surface_to_mesh);
    // Chords of length ~spacing sag by ~spacing^2 / 8 below the unit sphere: well under one spacing,
    // and the absolute error shrinks about fourfold per refinement.
    EXPECT_LT(e.mesh_to_surface->max, 0.2) << level;
    EXPECT_LT(e.surface_to_mesh->max, 0.2) << level;
    const double ms = e.mesh_to_surface->max * e.spacing, sm = e.surface_to_mesh->max * e.spacing;
    EXPECT_LT(ms, 0.5 * last_ms) << level;
    EXPECT_LT(sm, 0.5 * last_sm) << level;
    last_ms = ms;
    last_sm = sm;
    EXPECT_DOUBLE_EQ(*e.points_used, 1.0);
  }
}

TEST(EvaluateAnalytic, HoleAndBridgeAgainstAnalyticSphere) {
  const TriangleMesh full = icosphere(4);
  TriangleMesh holed = full;
  holed.triangles.clear();
  for (std::size_t f = 0; f < full.triangle_count(); ++f) {
    const Vector3d c = (vert(full, full.triangles[3 * f]) + vert(full, full.triangles[3 * f + 1]) + vert(full, full.triangles[3 * f + 2])) / 3;
    if (c.z() < 0.9) holed.triangles.insert(holed.triangles.end(), full.triangles.begin() + 3 * f, full.triangles.begin() + 3 * f + 3);
  }
  TriangleMesh bridged = full;
  add_face(bridged, 0, 3, 5);
  lfsrecon::EvalOptions o;
  o.shape = shape_of(lfsrecon::Shape::sphere);
  o.points = lfsrecon::PointView(full.vertices.data(), full.vertex_count());
  const auto eh = lfsrecon::evaluate_mesh(holed, o);
  const auto eb = lfsrecon::evaluate_mesh(bridged, o);
  EXPECT_GT(eh.surface_to_mesh->max, 3.0);
  EXPECT_LT(eh.mesh_to_surface->max, 0.2);
  EXPECT_GT(eb.mesh_to_surface->max, 5.0);
  EXPECT_LT(eb.surface_to_mesh->max, 0.2);
}


// A flap: one vertex of a hemisphere grid moved across the opposite edge of one of its faces turns
// some faces over while the mesh stays consistently oriented; the errors barely change.
TEST(EvaluateAnalytic, FoldedFacesCountsAFlapAndNothingElse) {
  const lfsrecon::ShapeParams p = shape_of(lfsrecon::Shape::hemisphere);
  const TriangleMesh m = lfsrecon::triangulate_surface(p, 32);
  lfsrecon::EvalOptions o;
  o.shape = p;
  o.points = lfsrecon::PointView(m.vertices.data(), m.vertex_count());
  o.min_surface_samples = 5000;
  o.max_surface_samples = 20000;
  const auto clean = lfsrecon::evaluate_mesh(m, o);
  ASSERT_TRUE(clean.folded_faces.has_value());
  EXPECT_EQ(*clean.folded_faces, 0u);
  // Pick the face nearest the pole's neighbourhood (away from the rim) and push its first vertex
  // through the opposite edge, staying on the sphere.
  TriangleMesh flap = m;
  std::size_t f = 0;
  for (std::size_t i = 0; i < m.triangle_count(); ++i)
    if (vert(m, m.triangles[3 * i]).z() > 0.5 && vert(m, m.triangles[3 * i]).z() < 0.8) { f = i; break; }
  const index_t a = m.triangles[3 * f], b = m.triangles[3 * f + 1], c = m.triangles[3 * f + 2];
  const Vector3d moved = (vert(m, b) + vert(m, c) - 0.6 * vert(m, a)).normalized();  // beyond edge (b, c)
  for (int d = 0; d < 3; ++d) flap.vertices[3 * a + static_cast<std::size_t>(d)] = moved[d];
  const auto folded = lfsrecon::evaluate_mesh(flap, o);
  ASSERT_TRUE(folded.folded_faces.has_value());
  EXPECT_GE(*folded.folded_faces, 1u);
  EXPECT_LT(*folded.folded_faces, 12u);
  EXPECT_LT(folded.mesh_to_surface->max, 0.5);
  // Not defined for a non-orientable shape.
  const lfsrecon::ShapeParams mp = shape_of(lfsrecon::Shape::moebius);
  const TriangleMesh mm = lfsrecon::triangulate_surface(mp, 32);
  o.shape = mp;
  o.points = lfsrecon::PointView(mm.vertices.data(), mm.vertex_count());
  EXPECT_FALSE(lfsrecon::evaluate_mesh(mm, o).folded_faces.has_value());
}

TEST(EvaluateAnalytic, TriangulatedShapesHaveTheirFacts) {
  using lfsrecon::Shape;
  for (Shape s : {Shape::sphere, Shape::torus, Shape::ellipsoid, Shape::disk, Shape::annulus, Shape::hemisphere,
                  Shape::cylinder, Shape::moebius, Shape::saddle}) {
    const lfsrecon::ShapeParams p = shape_of(s);
    const TriangleMesh m = lfsrecon::triangulate_surface(p, 32);
    const lfsrecon::SurfaceFacts facts = lfsrecon::surface_facts(p);
    const MeshTopology t = lfsrecon::mesh_topology(m);
    const std::string name(lfsrecon::shape_name(s));
    EXPECT_EQ(t.euler_characteristic, facts.euler_characteristic) << name;
    EXPECT_EQ(t.boundary_loops, static_cast<std::size_t>(facts.boundary_loops)) << name;
    EXPECT_EQ(t.components, static_cast<std::size_t>(facts.components)) << name;
    EXPECT_EQ(t.orientable, facts.orientable) << name;
    EXPECT_EQ(t.non_manifold_edges, 0u) << name;
    EXPECT_EQ(t.non_manifold_vertices, 0u) << name;
    EXPECT_EQ(t.open_boundary_chains, 0u) << name;
    EXPECT_EQ(t.isolated_vertices, 0u) << name;
    EXPECT_NEAR(lfsrecon::mesh_area(m), facts.area, 0.05 * facts.area) << name;
    // The grid mesh is close to its shape in both directions (a fraction of its own spacing).
    lfsrecon::EvalOptions o;
    o.shape = p;
    o.points = lfsrecon::PointView(m.vertices.data(), m.vertex_count());
    o.min_surface_samples = 5000;
    o.max_surface_samples = 20000;
    const auto e = lfsrecon::evaluate_mesh(m, o);
    EXPECT_LT(e.mesh_to_surface->max, 0.5) << name;
    EXPECT_LT(e.surface_to_mesh->max, 0.5) << name;
    EXPECT_DOUBLE_EQ(*e.points_used, 1.0) << name;
  }
}

TEST(EvaluateAnalytic, DeterministicAcrossThreadCounts) {
  const TriangleMesh m = torus_grid(48, 16);
  lfsrecon::EvalOptions o;
  o.shape = shape_of(lfsrecon::Shape::torus);
  o.points = lfsrecon::PointView(m.vertices.data(), m.vertex_count());
  const std::string j1 = lfsrecon::run_with_threads(1, [&] { return lfsrecon::to_json(lfsrecon::evaluate_mesh(m, o)); });
  const std::string j2 = lfsrecon::run_with_threads(2, [&] { return lfsrecon::to_json(lfsrecon::evaluate_mesh(m, o)); });
  const std::string j8 = lfsrecon::run_with_threads(8, [&] { return lfsrecon::to_json(lfsrecon::evaluate_mesh(m, o)); });
  EXPECT_EQ(j1, j2);
  EXPECT_EQ(j1, j8);
  const auto parsed = nlohmann::json::parse(j1);
  EXPECT_EQ(parsed["euler_characteristic"].get<int>(), 0);
  EXPECT_LT(parsed["mesh_to_surface"]["max"].get<double>(), 0.5);
}

// ------------------------------------------------------------------------------------------------
// With the readers: meshes that went through files

TEST(EvaluateWithIo, FileRoundTripKeepsTopologyAndPointsUsed) {
  const TriangleMesh m = cylinder_grid(20, 4);
  const auto dir = std::filesystem::temp_directory_path() / ("lfsrecon_test_eval_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  for (const char* ext : {"ply", "off", "obj"}) {
    const std::string path = (dir / (std::string("cyl.") + ext)).string();
    lfsrecon::write_mesh(path, m);
    const TriangleMesh back = lfsrecon::read_mesh(path);
    const MeshTopology a = lfsrecon::mesh_topology(m), b = lfsrecon::mesh_topology(back);
    expect_same(a, b);
    EXPECT_EQ(lfsrecon::count_points_used(back, lfsrecon::PointView(m.vertices.data(), m.vertex_count())), m.vertex_count())
        << ext;
  }
  std::filesystem::remove_all(dir);
}

TEST(EvaluateWithIo, FloatPlyVerticesMatchDoubleInputPoints) {
  // A mesh stored with float coordinates: the double input points match after the float round trip.
  const std::vector<double> pts = {0.1, 0.2, 0.3, 1.1, 0.2, 0.3, 0.1, 1.7, 0.3, 1.1, 1.7, 0.3, 9.1, 9.2, 9.3};
  std::string ply = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
                    "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
  for (int i = 0; i < 4; ++i) {
    char buf[128];
    std::snprintf(buf, sizeof buf, "%.9g %.9g %.9g\n", static_cast<double>(static_cast<float>(pts[3 * i])),
                  static_cast<double>(static_cast<float>(pts[3 * i + 1])), static_cast<double>(static_cast<float>(pts[3 * i + 2])));
    ply += buf;
  }
  ply += "4 0 1 3 2\n";  // a quad: fan-triangulated into two faces
  const TriangleMesh m = lfsrecon::read_mesh_from_memory(ply, "quad.ply", lfsrecon::PointCloudFormat::ply);
  ASSERT_EQ(m.triangle_count(), 2u);
  EXPECT_EQ(lfsrecon::count_points_used(m, lfsrecon::PointView(pts.data(), 5)), 4u);
  const MeshTopology t = lfsrecon::mesh_topology(m);
  EXPECT_EQ(t.boundary_loops, 1u);
  EXPECT_EQ(t.boundary_edges, 4u);
  EXPECT_EQ(t.euler_characteristic, 1);
  EXPECT_TRUE(t.consistently_oriented);
}

}  // namespace
