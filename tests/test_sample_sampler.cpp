// Tests of the samplers and per-point truth: determinism (seeds, thread counts), exact area
// measure, Poisson-disk bounds, adaptive density, noise/outlier options, near-boundary flags, and
// the sampling-radius estimator on lattices with exactly known r(s) and against a denser estimate.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/sample/lattice.hpp"
#include "lfsrecon/sample/surface.hpp"
#include "lfsrecon/sample/surface_mesh.hpp"
#include "lfsrecon/sample/surface_sample.hpp"

using namespace lfsrecon;

namespace {

Eigen::Vector3d pt(const std::vector<double>& xyz, std::size_t i) { return {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]}; }

bool same_bytes(const SurfaceSample& a, const SurfaceSample& b) {
  auto eq = [](const auto& x, const auto& y) {
    return x.size() == y.size() && (x.empty() || std::memcmp(x.data(), y.data(), x.size() * sizeof(x[0])) == 0);
  };
  return eq(a.cloud.xyz, b.cloud.xyz) && eq(a.cloud.normals, b.cloud.normals) && eq(a.lfs, b.lfs) &&
         eq(a.sampling_radius, b.sampling_radius) && eq(a.near_boundary, b.near_boundary) && eq(a.outlier, b.outlier) &&
         a.spacing == b.spacing;
}

double min_pair_distance(const std::vector<double>& xyz, std::size_t n) {
  // sort by x, sweep: O(n log n + n * window)
  std::vector<std::size_t> idx(n);
  for (std::size_t i = 0; i < n; ++i) idx[i] = i;
  std::sort(idx.begin(), idx.end(), [&](std::size_t a, std::size_t b) { return xyz[3 * a] < xyz[3 * b]; });
  double best = 1e300;
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n && xyz[3 * idx[j]] - xyz[3 * idx[i]] < best; ++j)
      best = std::min(best, (pt(xyz, idx[i]) - pt(xyz, idx[j])).norm());
  return best;
}

}  // namespace

TEST(Sampler, SameSeedSameBytesDifferentSeedsDiffer) {
  for (Sampling m : {Sampling::uniform, Sampling::blue, Sampling::adaptive}) {
    SampleOptions o;
    o.n = 3000;
    o.sampling = m;
    o.noise = 0.1;
    o.outliers = 0.01;
    o.sampling_radius_density = 16;
    const ShapeParams p{Shape::annulus, 0, 0, 0};
    const SurfaceSample a = sample_surface(p, o), b = sample_surface(p, o);
    EXPECT_TRUE(same_bytes(a, b));
    o.seed = 2;
    const SurfaceSample c = sample_surface(p, o);
    EXPECT_FALSE(same_bytes(a, c));
    EXPECT_NE(a.cloud.xyz[0], c.cloud.xyz[0]);
  }
}

TEST(Sampler, IndependentOfThreadCount) {
  SampleOptions o;
  o.n = 4000;
  o.sampling = Sampling::blue;
  o.sampling_radius_density = 16;
  const ShapeParams p{Shape::moebius, 0, 0, 0};
  o.lfs.surface_points = 4000;
  o.lfs.boundary_points = 512;
  const SurfaceSample one = run_with_threads(1, [&] { return sample_surface(p, o); });
  const SurfaceSample two = run_with_threads(2, [&] { return sample_surface(p, o); });
  const SurfaceSample eight = run_with_threads(8, [&] { return sample_surface(p, o); });
  EXPECT_TRUE(same_bytes(one, two));
  EXPECT_TRUE(same_bytes(one, eight));
}

TEST(Sampler, UniformFollowsTheAreaMeasure) {
  // fraction of samples in a region = its area fraction, the latter from a fine reference mesh
  for (Shape s : {Shape::sphere, Shape::torus, Shape::ellipsoid, Shape::disk, Shape::annulus, Shape::hemisphere,
                  Shape::cylinder, Shape::moebius, Shape::saddle}) {
    SCOPED_TRACE(std::string(shape_name(s)));
    const ShapeParams p = normalized({s, 0, 0, 0});
    Eigen::Vector3d lo, hi;
    bounding_box(p, lo, hi);
    const double cut = lo.x() + 0.7 * (hi.x() - lo.x());
    auto in = [&](const Eigen::Vector3d& x) { return x.x() > cut || (hi.z() > lo.z() && x.z() > lo.z() + 0.8 * (hi.z() - lo.z())); };
    const TriangleMesh m = triangulate_surface(p, 250);
    double a_in = 0, a_all = 0;
    for (std::size_t f = 0; f < m.triangle_count(); ++f) {
      const Eigen::Vector3d a = pt(m.vertices, m.triangles[3 * f]), b = pt(m.vertices, m.triangles[3 * f + 1]), c = pt(m.vertices, m.triangles[3 * f + 2]);
      const double ar = 0.5 * (b - a).cross(c - a).norm();
      a_all += ar;
      if (in((a + b + c) / 3)) a_in += ar;
    }
    const double expect = a_in / a_all;
    SampleOptions o;
    o.n = 40000;
    o.compute_sampling_radius = false;
    o.lfs.surface_points = 2000;
    o.lfs.boundary_points = 256;
    const SurfaceSample smp = sample_surface(p, o);
    std::size_t k = 0;
    for (std::size_t i = 0; i < smp.cloud.size(); ++i) k += in(pt(smp.cloud.xyz, i));
    const double frac = static_cast<double>(k) / static_cast<double>(o.n);
    const double sigma = std::sqrt(expect * (1 - expect) / static_cast<double>(o.n));
    EXPECT_NEAR(frac, expect, 4.5 * sigma + 2e-3);
  }
}

TEST(Sampler, TruthPerPointMatchesTheShape) {
  for (Shape s : {Shape::torus, Shape::ellipsoid, Shape::disk, Shape::hemisphere, Shape::cylinder}) {
    SCOPED_TRACE(std::string(shape_name(s)));
    const ShapeParams p = normalized({s, 0, 0, 0});
    SampleOptions o;
    o.n = 2000;
    o.compute_sampling_radius = false;
    const SurfaceSample smp = sample_surface(p, o);
    ASSERT_EQ(smp.cloud.size(), o.n);
    ASSERT_TRUE(smp.cloud.has_normals());
    for (std::size_t i = 0; i < o.n; ++i) {
      const Eigen::Vector3d x = pt(smp.cloud.xyz, i);
      EXPECT_LT((closest_point(p, x) - x).norm(), 1e-12);
      EXPECT_NEAR(smp.lfs[i], lfs_analytic(p, x), 1e-12 * smp.lfs[i]);  // same point up to the projection's rounding
      const Eigen::Vector3d n(smp.cloud.normals[3 * i], smp.cloud.normals[3 * i + 1], smp.cloud.normals[3 * i + 2]);
      EXPECT_GT(n.dot(surface_normal(p, x)), 1 - 1e-6);
      EXPECT_EQ(smp.near_boundary[i] != 0, boundary_distance(p, x) < smp.spacing);
    }
    EXPECT_EQ(smp.facts.area, surface_facts(p).area);
  }
}

// Blue-noise options for the sampler's own tests: no r(s), and a coarse lfs truth (not read here).
SampleOptions cheap_blue(std::size_t n, std::uint64_t seed = 1) {
  SampleOptions o;
  o.n = n;
  o.seed = seed;
  o.sampling = Sampling::blue;
  o.compute_sampling_radius = false;
  o.lfs.surface_points = 2000;
  o.lfs.boundary_points = 256;
  return o;
}

TEST(Sampler, BlueNoiseRespectsThePoissonRadiusAndCovers) {
  for (Shape s : {Shape::sphere, Shape::disk, Shape::moebius}) {
    SCOPED_TRACE(std::string(shape_name(s)));
    const ShapeParams p = normalized({s, 0, 0, 0});
    const SampleOptions o = cheap_blue(5000);
    const SurfaceSample smp = sample_surface(p, o);
    ASSERT_EQ(smp.cloud.size(), o.n);
    ASSERT_GT(smp.poisson_radius, 0);
    EXPECT_GE(min_pair_distance(smp.cloud.xyz, o.n), smp.poisson_radius);
    // near-maximal packing: radius close to the random-sequential-adsorption value
    // sqrt(area / (1.44 n)) and every surface point within 2.5 radii of a sample
    EXPECT_NEAR(smp.poisson_radius / std::sqrt(smp.facts.area / (1.44 * static_cast<double>(o.n))), 1.0, 0.15);
    SampleOptions d = o;
    d.sampling = Sampling::uniform;
    d.n = 20000;
    d.seed = 99;
    const SurfaceSample dense = sample_surface(p, d);
    double worst = 0;
    for (std::size_t i = 0; i < dense.cloud.size(); ++i) {
      double best = 1e300;
      const Eigen::Vector3d q = pt(dense.cloud.xyz, i);
      for (std::size_t j = 0; j < smp.cloud.size(); ++j) best = std::min(best, (pt(smp.cloud.xyz, j) - q).squaredNorm());
      worst = std::max(worst, std::sqrt(best));
    }
    EXPECT_LT(worst, 2.5 * smp.poisson_radius);
  }
}

// A maximal Poisson-disk sample of a surface with boundary covers its boundary curves: every rim
// point within the radius of a sample (the rim darts are r / 32 apart, hence the small slack).
// Before the rim darts, blue 20k disk seed 2 left a rim point 1.47 radii from the nearest sample.
TEST(Sampler, BlueNoiseCoversTheBoundaryCurves) {
  auto rim = [](const ShapeParams& p, double t) -> std::vector<Eigen::Vector3d> {
    const double c = std::cos(t), s = std::sin(t);
    switch (p.shape) {
      case Shape::disk: return {{p.a * c, p.a * s, 0}};
      case Shape::annulus: return {{p.a * c, p.a * s, 0}, {p.b * c, p.b * s, 0}};
      case Shape::cylinder: return {{p.a * c, p.a * s, 0}, {p.a * c, p.a * s, p.b}};
      default: {  // moebius, t in [0, 2 pi) covers v = 2t in [0, 4 pi)
        const double v = 2 * t, rho = p.a + p.b * std::cos(t);
        return {{rho * std::cos(v), rho * std::sin(v), p.b * std::sin(t)}};
      }
    }
  };
  for (Shape sh : {Shape::disk, Shape::annulus, Shape::cylinder, Shape::moebius})
    for (std::uint64_t seed : {1u, 2u}) {
      SCOPED_TRACE(std::string(shape_name(sh)) + " seed " + std::to_string(seed));
      const ShapeParams p = normalized({sh, 0, 0, 0});
      const SampleOptions o = cheap_blue(5000, seed);
      const SurfaceSample smp = sample_surface(p, o);
      ASSERT_EQ(smp.cloud.size(), o.n);
      EXPECT_GE(min_pair_distance(smp.cloud.xyz, o.n), smp.poisson_radius);
      std::vector<Eigen::Vector3d> near;  // only samples within two radii of a rim can be nearest
      for (std::size_t j = 0; j < smp.cloud.size(); ++j)
        if (boundary_distance(p, pt(smp.cloud.xyz, j)) < 2 * smp.poisson_radius) near.push_back(pt(smp.cloud.xyz, j));
      double worst = 0;
      for (int i = 0; i < 4096; ++i)
        for (const Eigen::Vector3d& q : rim(p, 2 * M_PI * (i + 0.5) / 4096)) {
          double best = 1e300;
          for (const Eigen::Vector3d& x : near) best = std::min(best, (x - q).squaredNorm());
          worst = std::max(worst, std::sqrt(best));
        }
      EXPECT_LE(worst, smp.poisson_radius * (1 + 1.0 / 16));
    }
}

TEST(Sampler, AdaptiveDensityFollowsLfs) {
  // disk: lfs = 2a - rho, from 2 at the centre to 1 at the rim; spacing should scale with lfs
  const ShapeParams p = normalized({Shape::disk, 1, 0, 0});
  SampleOptions o;
  o.n = 6000;
  o.sampling = Sampling::adaptive;
  o.compute_sampling_radius = false;
  const SurfaceSample smp = sample_surface(p, o);
  ASSERT_EQ(smp.cloud.size(), o.n);
  const double k = smp.poisson_radius;
  double inner = 0, outer = 0;
  int ni = 0, no = 0;
  for (std::size_t i = 0; i < o.n; ++i) {
    const Eigen::Vector3d x = pt(smp.cloud.xyz, i);
    double nn = 1e300;
    for (std::size_t j = 0; j < o.n; ++j)
      if (j != i) {
        const Eigen::Vector3d y = pt(smp.cloud.xyz, j);
        const double d = (x - y).norm();
        EXPECT_GE(d, k * std::min(smp.lfs[i], smp.lfs[j]) * (1 - 1e-12));
        nn = std::min(nn, d);
      }
    const double rho = std::hypot(x.x(), x.y());
    if (rho < 0.3) { inner += nn / smp.lfs[i]; ++ni; }
    if (rho > 0.6 && rho < 0.9) { outer += nn / smp.lfs[i]; ++no; }
  }
  ASSERT_GT(ni, 50);
  ASSERT_GT(no, 50);
  EXPECT_NEAR((inner / ni) / (outer / no), 1.0, 0.15);  // nn distance / lfs about constant
  // and the count per area is higher near the rim (lfs smaller): density ratio ~ (lfs ratio)^2
  EXPECT_GT(static_cast<double>(no) / (M_PI * (0.81 - 0.36)), 1.5 * static_cast<double>(ni) / (M_PI * 0.09));
}

TEST(Sampler, NoiseIsGaussianAlongTheNormal) {
  const ShapeParams p = normalized({Shape::sphere, 1, 0, 0});
  SampleOptions o;
  o.n = 20000;
  o.noise = 0.5;
  o.compute_sampling_radius = false;
  const SurfaceSample smp = sample_surface(p, o);
  double m = 0, v = 0;
  for (std::size_t i = 0; i < o.n; ++i) {
    const Eigen::Vector3d x = pt(smp.cloud.xyz, i);
    const Eigen::Vector3d n(smp.cloud.normals[3 * i], smp.cloud.normals[3 * i + 1], smp.cloud.normals[3 * i + 2]);
    EXPECT_LT(x.normalized().cross(n.cast<double>()).norm(), 1e-6);  // displaced radially only
    const double e = x.norm() - 1;
    m += e;
    v += e * e;
  }
  const double nn = static_cast<double>(o.n);
  m /= nn;
  v = v / nn - m * m;
  const double sigma = 0.5 * smp.spacing;
  EXPECT_NEAR(m, 0, 5 * sigma / std::sqrt(nn));
  EXPECT_NEAR(std::sqrt(v) / sigma, 1.0, 0.03);
}

TEST(Sampler, OutliersAreAppendedFlaggedAndInTheBox) {
  const ShapeParams p = normalized({Shape::torus, 0, 0, 0});
  SampleOptions o;
  o.n = 3000;
  o.outliers = 0.05;
  o.compute_sampling_radius = true;
  o.sampling_radius_density = 8;
  const SurfaceSample smp = sample_surface(p, o);
  ASSERT_EQ(smp.cloud.size(), 3150u);
  Eigen::Vector3d lo, hi;
  bounding_box(p, lo, hi);
  const Eigen::Vector3d pad = 0.1 * (hi - lo) + Eigen::Vector3d::Constant(1e-12);
  std::size_t off = 0;
  for (std::size_t i = 0; i < smp.cloud.size(); ++i) {
    const bool out = i >= o.n;
    EXPECT_EQ(smp.outlier[i] != 0, out);
    EXPECT_EQ(std::isnan(smp.lfs[i]), out);
    EXPECT_EQ(std::isnan(smp.sampling_radius[i]), out);
    const Eigen::Vector3d x = pt(smp.cloud.xyz, i);
    if (out) {
      EXPECT_TRUE(((x - (lo - pad)).array() >= 0).all() && ((hi + pad - x).array() >= 0).all());
      off += (closest_point(p, x) - x).norm() > 0.05;
    }
  }
  EXPECT_GT(off, 100u);  // uniform in the box: most are far from the surface
}

TEST(Sampler, NearBoundaryFlagOnTheDisk) {
  SampleOptions o;
  o.n = 5000;
  o.compute_sampling_radius = false;
  const SurfaceSample smp = sample_surface({Shape::disk, 1, 0, 0}, o);
  std::size_t k = 0;
  for (std::size_t i = 0; i < o.n; ++i) {
    const Eigen::Vector3d x = pt(smp.cloud.xyz, i);
    EXPECT_EQ(smp.near_boundary[i] != 0, 1 - std::hypot(x.x(), x.y()) < smp.spacing);
    k += smp.near_boundary[i];
  }
  EXPECT_GT(k, 0u);
}

TEST(Sampler, RejectsBadOptions) {
  SampleOptions o;
  o.n = 1;
  EXPECT_THROW(sample_surface({}, o), Error);
  o.n = 100;
  o.noise = -1;
  EXPECT_THROW(sample_surface({}, o), Error);
}

// ------------------------------------------------------------------ sampling radius

TEST(SamplingRadius, ExactOnHexagonalAndSquareLatticesAndTheCylinder) {
  const LatticeFixture fx[] = {lattice_on_disk(LatticeKind::hexagonal, 0.06, 1.0), lattice_on_disk(LatticeKind::square, 0.06, 1.0),
                               hex_lattice_on_cylinder(0.06, 40, 16)};
  EXPECT_DOUBLE_EQ(fx[0].exact_r, 0.06 / std::sqrt(3.0));
  EXPECT_DOUBLE_EQ(fx[1].exact_r, 0.06 / std::sqrt(2.0));
  EXPECT_LT(fx[2].exact_r, fx[0].exact_r);  // chords are shorter than arcs
  EXPECT_NEAR(cylinder_lattice_radius(0.06, 100000), 0.06 / std::sqrt(3.0), 1e-12);
  for (const auto& f : fx) {
    std::size_t interior = 0;
    for (auto v : f.interior) interior += v;
    ASSERT_GT(interior, 400u);
    const auto r = sampling_radius(f.shape, f.cloud.view());
    SamplingRadiusOptions raw;
    raw.refine = false;
    const auto r0 = sampling_radius(f.shape, f.cloud.view(), raw);
    double worst = 0, worst_raw = 0;
    for (std::size_t i = 0; i < r.size(); ++i) {
      EXPECT_LE(r0[i], r[i]);  // refinement only moves towards the true maximum
      if (!f.interior[i]) continue;
      worst = std::max(worst, std::abs(r[i] - f.exact_r) / f.exact_r);
      worst_raw = std::max(worst_raw, std::abs(r0[i] - f.exact_r) / f.exact_r);
    }
    EXPECT_LT(worst, 1e-9);
    EXPECT_GT(worst_raw, 1e-3);  // the refinement is what makes it exact
  }
}

TEST(SamplingRadius, RandomSampleAgreesWithAMuchDenserEstimate) {
  for (Shape s : {Shape::sphere, Shape::annulus, Shape::saddle}) {
    SCOPED_TRACE(std::string(shape_name(s)));
    const ShapeParams p = normalized({s, 0, 0, 0});
    SampleOptions o;
    o.n = 300;
    o.compute_sampling_radius = false;
    o.lfs.surface_points = 1000;
    o.lfs.boundary_points = 128;
    const SurfaceSample smp = sample_surface(p, o);
    const auto r = sampling_radius(p, smp.cloud.view());
    SamplingRadiusOptions dense;
    dense.density = 4000;
    dense.refine = false;
    const auto rd = sampling_radius(p, smp.cloud.view(), dense);
    double mean = 0;
    for (std::size_t i = 0; i < r.size(); ++i) {
      EXPECT_LE(rd[i], r[i] * (1 + 1e-9));  // a dense estimate is a lower bound of the true value
      // the dense reference itself misses thin corners of elongated cells (its typical deficit is
      // ~1 %, a few per cent at worst): the refined value may exceed it by that much, not more
      EXPECT_LE(r[i], rd[i] * 1.15);
      mean += r[i] / rd[i] - 1;
    }
    EXPECT_LT(mean / static_cast<double>(r.size()), 0.025);
  }
}
