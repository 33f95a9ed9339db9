// Tests of the analytic surfaces themselves: names and parameters, topology facts checked on the
// reference triangulations, areas, closest points against brute force, normals, boundary distance,
// and the local feature size: numeric (shrinking-ball medial axes) against the closed forms.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <vector>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/sample/lfs_truth.hpp"
#include "lfsrecon/sample/surface.hpp"
#include "lfsrecon/sample/surface_mesh.hpp"
#include "lfsrecon/sample/surface_sample.hpp"

using namespace lfsrecon;

namespace {

const Shape kAll[] = {Shape::sphere, Shape::torus, Shape::ellipsoid, Shape::disk, Shape::annulus,
                      Shape::hemisphere, Shape::cylinder, Shape::moebius, Shape::saddle};

Eigen::Vector3d pt(const std::vector<double>& xyz, std::size_t i) { return {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]}; }

struct MeshTopology {
  int euler = 0, boundary_loops = 0;
  bool manifold_edges = true, orientable = true;
  double area = 0;
};

// Euler characteristic, boundary loops (cycles of edges with one triangle), and orientability by
// propagating triangle orientations across interior edges.
MeshTopology topology(const TriangleMesh& m) {
  MeshTopology t;
  std::map<std::pair<index_t, index_t>, std::vector<std::size_t>> edges;
  const std::size_t nf = m.triangle_count();
  for (std::size_t f = 0; f < nf; ++f)
    for (int k = 0; k < 3; ++k) {
      index_t a = m.triangles[3 * f + k], b = m.triangles[3 * f + (k + 1) % 3];
      edges[{std::min(a, b), std::max(a, b)}].push_back(f);
    }
  t.euler = static_cast<int>(m.vertex_count()) - static_cast<int>(edges.size()) + static_cast<int>(nf);
  std::map<index_t, std::vector<index_t>> bnext;
  for (const auto& [e, fs] : edges) {
    if (fs.size() > 2) t.manifold_edges = false;
    if (fs.size() == 1) { bnext[e.first].push_back(e.second); bnext[e.second].push_back(e.first); }
  }
  std::set<index_t> seen;
  for (const auto& [v, nb] : bnext) {
    if (nb.size() != 2) t.manifold_edges = false;
    if (seen.count(v)) continue;
    ++t.boundary_loops;
    std::vector<index_t> stack{v};
    while (!stack.empty()) {
      const index_t x = stack.back();
      stack.pop_back();
      if (!seen.insert(x).second) continue;
      for (index_t y : bnext[x]) stack.push_back(y);
    }
  }
  // orientation propagation: sign[f] * (direction of edge a->b in f) must be opposite in neighbours
  std::vector<int> sign(nf, 0);
  auto dir = [&](std::size_t f, index_t a, index_t b) {
    for (int k = 0; k < 3; ++k)
      if (m.triangles[3 * f + k] == a && m.triangles[3 * f + (k + 1) % 3] == b) return 1;
    return -1;
  };
  for (std::size_t s = 0; s < nf; ++s) {
    if (sign[s]) continue;
    sign[s] = 1;
    std::vector<std::size_t> st{s};
    while (!st.empty()) {
      const std::size_t f = st.back();
      st.pop_back();
      for (int k = 0; k < 3; ++k) {
        index_t a = m.triangles[3 * f + k], b = m.triangles[3 * f + (k + 1) % 3];
        for (std::size_t g : edges[{std::min(a, b), std::max(a, b)}]) {
          if (g == f) continue;
          const int want = -sign[f] * dir(f, a, b) * dir(g, a, b);
          if (!sign[g]) { sign[g] = want; st.push_back(g); }
          else if (sign[g] != want) t.orientable = false;
        }
      }
    }
  }
  for (std::size_t f = 0; f < nf; ++f) {
    const Eigen::Vector3d a = pt(m.vertices, m.triangles[3 * f]), b = pt(m.vertices, m.triangles[3 * f + 1]), c = pt(m.vertices, m.triangles[3 * f + 2]);
    t.area += 0.5 * (b - a).cross(c - a).norm();
  }
  return t;
}

std::vector<Eigen::Vector3d> dense_points(const ShapeParams& p, std::size_t n, std::uint64_t seed) {
  SampleOptions o;
  o.n = n;
  o.seed = seed;
  o.compute_sampling_radius = false;
  o.lfs.surface_points = 200;  // the lfs is not looked at here: keep the numeric truth cheap
  o.lfs.boundary_points = 32;
  const SurfaceSample s = sample_surface(p, o);
  std::vector<Eigen::Vector3d> v;
  for (std::size_t i = 0; i < s.cloud.size(); ++i) v.push_back(pt(s.cloud.xyz, i));
  return v;
}

}  // namespace

TEST(Surface, NamesRoundTripAndUnknownNameThrows) {
  for (Shape s : kAll) EXPECT_EQ(shape_from_name(shape_name(s)), s);
  try {
    (void)shape_from_name("cube");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::invalid_argument);
    EXPECT_NE(std::string(e.what()).find("moebius"), std::string::npos);
  }
}

TEST(Surface, NormalizedDefaultsAndImpossibleShapes) {
  const ShapeParams t = normalized({Shape::torus, 0, 0, 0});
  EXPECT_EQ(t.a, 1.0);
  EXPECT_EQ(t.b, 0.3);
  const ShapeParams e = normalized({Shape::ellipsoid, 2, 0, 0});
  EXPECT_EQ(e.a, 2.0);
  EXPECT_EQ(e.b, 0.7);
  EXPECT_EQ(e.c, 0.5);
  EXPECT_THROW(normalized({Shape::annulus, 1, 1.5, 0}), Error);
  EXPECT_THROW(normalized({Shape::torus, 1, 1, 0}), Error);
  EXPECT_THROW(normalized({Shape::moebius, 0.3, 0.4, 0}), Error);
  EXPECT_THROW(normalized({Shape::sphere, std::nan(""), 0, 0}), Error);
}

TEST(Surface, FactsMatchTheReferenceTriangulation) {
  for (Shape s : kAll) {
    SCOPED_TRACE(std::string(shape_name(s)));
    const ShapeParams p = normalized({s, 0, 0, 0});
    const SurfaceFacts f = surface_facts(p);
    const TriangleMesh coarse = triangulate_surface(p, 24), fine = triangulate_surface(p, 96);
    const MeshTopology tc = topology(coarse), tf = topology(fine);
    EXPECT_TRUE(tf.manifold_edges);
    EXPECT_EQ(tf.euler, f.euler_characteristic);
    EXPECT_EQ(tc.euler, f.euler_characteristic);
    EXPECT_EQ(tf.boundary_loops, f.boundary_loops);
    EXPECT_EQ(tf.orientable, f.orientable);
    EXPECT_EQ(f.boundary_loops > 0, has_boundary(s));
    // inscribed meshes converge to the area with O(h^2) error
    EXPECT_NEAR(tf.area / f.area, 1.0, 2e-3);
    EXPECT_LT(std::abs(tf.area - f.area), std::abs(tc.area - f.area));
  }
}

TEST(Surface, AreaClosedFormsAgainstKnownValues) {
  EXPECT_NEAR(surface_facts({Shape::sphere, 2, 0, 0}).area, 16 * M_PI, 1e-12);
  EXPECT_NEAR(surface_facts({Shape::torus, 1, 0.3, 0}).area, 4 * M_PI * M_PI * 0.3, 1e-12);
  // ellipsoid with two equal axes = oblate spheroid (closed form)
  const double a = 1, c = 0.5, e = std::sqrt(1 - c * c / (a * a));
  const double oblate = 2 * M_PI * a * a * (1 + (1 - e * e) / e * std::atanh(e));
  EXPECT_NEAR(surface_facts({Shape::ellipsoid, a, a, c}).area, oblate, 1e-9);
  // Möbius strip of vanishing width tends to the band 2 pi R * 2w
  EXPECT_NEAR(surface_facts({Shape::moebius, 1, 0.01, 0}).area, 2 * M_PI * 0.02, 1e-6);
}

TEST(Surface, MeshesHaveNoDuplicateVerticesAndLieOnTheSurface) {
  for (Shape s : kAll) {
    SCOPED_TRACE(std::string(shape_name(s)));
    const ShapeParams p = normalized({s, 0, 0, 0});
    const TriangleMesh m = triangulate_surface(p, 20);
    std::vector<std::array<double, 3>> v;
    for (std::size_t i = 0; i < m.vertex_count(); ++i) {
      const Eigen::Vector3d x = pt(m.vertices, i);
      EXPECT_LT((closest_point(p, x) - x).norm(), 1e-9);
      v.push_back({std::round(x.x() * 1e8), std::round(x.y() * 1e8), std::round(x.z() * 1e8)});
    }
    std::sort(v.begin(), v.end());
    EXPECT_EQ(std::unique(v.begin(), v.end()), v.end());
  }
  EXPECT_THROW(triangulate_surface({Shape::sphere, 0, 0, 0}, 2), Error);
}

TEST(Surface, ClosestPointIsIdempotentAndBeatsBruteForce) {
  for (Shape s : kAll) {
    SCOPED_TRACE(std::string(shape_name(s)));
    const ShapeParams p = normalized({s, 0, 0, 0});
    const auto dense = dense_points(p, 40000, 77);
    Eigen::Vector3d lo, hi;
    bounding_box(p, lo, hi);
    const Eigen::Vector3d ext = (hi - lo).cwiseMax(Eigen::Vector3d::Constant(0.2));
    for (int k = 0; k < 60; ++k) {
      // points near the surface and far from it
      const double sc = k < 40 ? 0.1 : 1.0;
      const Eigen::Vector3d q = dense[static_cast<std::size_t>(k) * 97] +
                                sc * Eigen::Vector3d(std::sin(1.7 * k), std::cos(2.3 * k), std::sin(0.9 * k + 1)).cwiseProduct(ext);
      const Eigen::Vector3d c = closest_point(p, q);
      EXPECT_LT((closest_point(p, c) - c).norm(), 1e-9);
      double brute = 1e300;
      for (const auto& y : dense) brute = std::min(brute, (y - q).norm());
      EXPECT_LE((c - q).norm(), brute + 1e-12);
    }
  }
}

TEST(Surface, NormalsAreUnitAndOrthogonalToTheSurface) {
  for (Shape s : kAll) {
    SCOPED_TRACE(std::string(shape_name(s)));
    const ShapeParams p = normalized({s, 0, 0, 0});
    const auto pts = dense_points(p, 200, 5);
    for (const auto& x : pts) {
      const Eigen::Vector3d n = surface_normal(p, x);
      EXPECT_NEAR(n.norm(), 1.0, 1e-12);
      // nearby surface points in a few directions lie in the tangent plane to first order
      const Eigen::Vector3d t1 = n.unitOrthogonal(), t2 = n.cross(t1);
      for (const Eigen::Vector3d& t : {t1, t2}) {
        const Eigen::Vector3d y = closest_point(p, x + 1e-5 * t);
        if ((y - x).norm() < 5e-6) continue;  // clamped at the boundary
        EXPECT_LT(std::abs(n.dot(y - x)), 1e-6 * (y - x).norm() + 2e-9);
      }
    }
  }
}

TEST(Surface, BoundaryDistanceMatchesADensePolyline) {
  for (Shape s : {Shape::disk, Shape::annulus, Shape::hemisphere, Shape::cylinder, Shape::moebius, Shape::saddle}) {
    SCOPED_TRACE(std::string(shape_name(s)));
    const ShapeParams p = normalized({s, 0, 0, 0});
    // dense boundary: the boundary vertices of a fine reference mesh
    const TriangleMesh m = triangulate_surface(p, 200);
    std::map<std::pair<index_t, index_t>, int> cnt;
    for (std::size_t f = 0; f < m.triangle_count(); ++f)
      for (int k = 0; k < 3; ++k) {
        index_t a = m.triangles[3 * f + k], b = m.triangles[3 * f + (k + 1) % 3];
        ++cnt[{std::min(a, b), std::max(a, b)}];
      }
    std::set<index_t> bv;
    for (const auto& [e, c] : cnt)
      if (c == 1) { bv.insert(e.first); bv.insert(e.second); }
    const auto pts = dense_points(p, 50, 3);
    for (const auto& x : pts) {
      double brute = 1e300;
      for (index_t v : bv) brute = std::min(brute, (pt(m.vertices, v) - x).norm());
      const double d = boundary_distance(p, x);
      EXPECT_LE(d, brute + 1e-12);
      EXPECT_GT(d, brute - 2e-3);  // polyline vertex spacing ~ 2 pi / 800
    }
  }
  EXPECT_TRUE(std::isinf(boundary_distance({Shape::torus, 0, 0, 0}, {1, 0, 0})));
}

// ------------------------------------------------------------------ local feature size

TEST(Lfs, ClosedFormsAtKnownPoints) {
  EXPECT_DOUBLE_EQ(lfs_analytic({Shape::sphere, 2, 0, 0}, {0, 0, 5}), 2.0);
  EXPECT_DOUBLE_EQ(lfs_analytic({Shape::torus, 1, 0.3, 0}, {0.7, 0, 0}), 0.3);
  EXPECT_NEAR(lfs_analytic({Shape::torus, 0.5, 0.3, 0}, {0.2, 0, 0}), 0.2, 1e-15);  // z-axis closer than the core
  EXPECT_DOUBLE_EQ(lfs_analytic({Shape::disk, 1, 0, 0}, {0, 0, 0}), 2.0);
  EXPECT_DOUBLE_EQ(lfs_analytic({Shape::disk, 1, 0, 0}, {1, 0, 0}), 1.0);
  EXPECT_NEAR(lfs_analytic({Shape::annulus, 1, 0.4, 0}, {0.7, 0, 0}), 0.6, 1e-15);
  EXPECT_NEAR(lfs_analytic({Shape::cylinder, 0.5, 0.6, 0}, {0.5, 0, 0}), 0.3, 1e-15);
  // ellipsoid: at the end of the longest axis, the ball of radius c^2/a (smallest curvature radius)
  EXPECT_NEAR(lfs_analytic({Shape::ellipsoid, 1, 0.7, 0.5}, {2, 0, 0}), 0.25, 1e-12);
  EXPECT_NEAR(lfs_analytic({Shape::ellipsoid, 1, 0.7, 0.5}, {0, 0, 2}), 0.5, 1e-12);
  EXPECT_THROW((void)lfs_analytic({Shape::moebius, 0, 0, 0}, {1, 0, 0}), Error);
}

TEST(Lfs, NumericEqualsClosedFormWhereBothExist) {
  const ShapeParams shapes[] = {{Shape::sphere, 1, 0, 0},      {Shape::torus, 1, 0.3, 0},  {Shape::torus, 0.5, 0.3, 0},
                                {Shape::ellipsoid, 1, 0.7, 0.5}, {Shape::disk, 1, 0, 0},    {Shape::annulus, 1, 0.4, 0},
                                {Shape::annulus, 1, 0.15, 0},  {Shape::hemisphere, 1, 0, 0}, {Shape::cylinder, 0.5, 1.5, 0},
                                {Shape::cylinder, 0.5, 0.6, 0}};
  LfsTruthOptions o;
  o.force_numeric = true;
  o.surface_points = 15000;
  o.boundary_points = 1024;
  for (const ShapeParams& p : shapes) {
    SCOPED_TRACE(std::string(shape_name(p.shape)) + " " + std::to_string(p.a) + " " + std::to_string(p.b));
    const LfsTruth num(p, o);
    ASSERT_TRUE(num.has_numeric());
    const auto pts = dense_points(p, 2000, 11);
    double worst = 0, mean = 0;
    for (const auto& x : pts) {
      const double a = lfs_analytic(p, x), b = num(x);
      worst = std::max(worst, std::abs(b - a) / a);
      mean += std::abs(b - a) / a;
    }
    mean /= static_cast<double>(pts.size());
    EXPECT_LT(worst, 0.02);
    EXPECT_LT(mean, 0.003);
  }
}

TEST(Lfs, NumericBoundaryMedialDistanceOfCircles) {
  LfsTruthOptions o;
  o.force_numeric = true;
  o.surface_points = 2000;
  o.boundary_points = 1024;
  const LfsTruth disk({Shape::disk, 1, 0, 0}, o);
  EXPECT_NEAR(disk.numeric_boundary_medial_distance({1, 0, 0}), 1.0, 1e-9);  // the axis line
  EXPECT_TRUE(std::isinf(disk.numeric_interior({0.3, 0.2, 0})));             // a flat disk has no medial axis
  const LfsTruth ann({Shape::annulus, 1, 0.4, 0}, o);                         // axis and cylinder rho = 0.7
  EXPECT_NEAR(ann.numeric_boundary_medial_distance({1, 0, 0}), 0.3, 1e-3);
  EXPECT_NEAR(ann.numeric_boundary_medial_distance({0, 0.4, 0}), 0.3, 1e-3);
  const LfsTruth cyl({Shape::cylinder, 0.5, 0.6, 0}, o);  // plane z = 0.3 is closer than the axis
  EXPECT_NEAR(cyl.numeric_boundary_medial_distance({0.5, 0, 0}), 0.3, 1e-3);
}

TEST(Lfs, NumericTruthIsOneLipschitzAndBelowCurvatureRadius) {
  LfsTruthOptions o;
  o.surface_points = 8000;
  o.boundary_points = 1024;
  for (Shape s : {Shape::moebius, Shape::saddle}) {
    SCOPED_TRACE(std::string(shape_name(s)));
    const ShapeParams p = normalized({s, 0, 0, 0});
    const LfsTruth t(p, o);
    EXPECT_FALSE(t.uses_closed_form());
    const auto pts = dense_points(p, 600, 21);
    std::vector<double> l;
    for (const auto& x : pts) {
      l.push_back(t(x));
      EXPECT_GT(l.back(), 0.0);
      EXPECT_TRUE(std::isfinite(l.back()));
    }
    for (std::size_t i = 0; i < pts.size(); ++i)
      for (std::size_t j = i + 1; j < pts.size(); j += 7) EXPECT_LE(std::abs(l[i] - l[j]), (pts[i] - pts[j]).norm() * (1 + 1e-9) + 1e-3);
  }
  // saddle: principal curvatures +-2c at the origin, so the medial axis is within 1/(2c) of it
  const ShapeParams sp = normalized({Shape::saddle, 1, 0, 0.5});
  const LfsTruth ts(sp, o);
  EXPECT_LE(ts({0, 0, 0}), 1.0 * 1.01);
  EXPECT_GE(ts({0, 0, 0}), 0.9);
}
