// End-to-end reconstruction of every fixture shape (issue 5 §4): blue-noise samples of 20k points
// of the nine analytic surfaces, and area-uniform random samples of 50k points of the sphere, the
// disk and the Möbius strip. Each must give the exact topology of the surface (Euler
// characteristic, boundary loops, orientability, one component), a manifold mesh without
// degenerate or duplicate triangles, and at least 99.9% of the points used. The geometric bounds
// (surface -> mesh <= 1 spacing, mesh -> surface <= 0.1 spacing) are asserted where they hold;
// where they do not yet, the DISABLED_ tests below carry the measured values.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "lfsrecon/eval/evaluate.hpp"
#include "lfsrecon/mesh/reconstruct.hpp"
#include "lfsrecon/sample/surface.hpp"
#include "lfsrecon/sample/surface_sample.hpp"

namespace {
using namespace lfsrecon;

struct ShapeRun {
  SurfaceSample sample;
  Reconstruction rec;
  MeshEvaluation eval;
};

ShapeRun compute(Shape shape, std::size_t n, Sampling sampling, std::uint64_t seed, std::size_t region_points) {
  ShapeParams p;
  p.shape = shape;
  p = normalized(p);
  SampleOptions so;
  so.n = n;
  so.sampling = sampling;
  so.seed = seed;
  so.compute_sampling_radius = false;
  // The per-point lfs truth is not used here; a coarse one keeps the numeric shapes cheap.
  so.lfs.surface_points = 2000;
  so.lfs.boundary_points = 256;
  ShapeRun r{sample_surface(p, so), {}, {}};
  ReconstructOptions ro;
  if (region_points > 0) ro.reinsert.region_points = region_points;
  r.rec = reconstruct(r.sample.cloud.view(), ro);
  EvalOptions eo;
  eo.points = r.sample.cloud.view();
  eo.shape = p;
  r.eval = evaluate_mesh(r.rec.mesh, eo);
  return r;
}

// Several suites look at the same reconstruction; each is computed once per test program.
// region_points 0: the default options.
const ShapeRun& run(Shape shape, std::size_t n, Sampling sampling, std::uint64_t seed = 1, std::size_t region_points = 0) {
  static std::map<std::tuple<Shape, std::size_t, Sampling, std::uint64_t, std::size_t>, ShapeRun> cache;
  const auto key = std::make_tuple(shape, n, sampling, seed, region_points);
  auto it = cache.find(key);
  if (it == cache.end()) it = cache.emplace(key, compute(shape, n, sampling, seed, region_points)).first;
  return it->second;
}

void expect_topology(const ShapeRun& r) {
  const MeshTopology& t = r.eval.topology;
  const SurfaceFacts& f = r.sample.facts;
  EXPECT_EQ(t.euler_characteristic, f.euler_characteristic);
  EXPECT_EQ(t.boundary_loops, static_cast<std::size_t>(f.boundary_loops));
  EXPECT_EQ(r.rec.boundary_loops.size(), static_cast<std::size_t>(f.boundary_loops));
  EXPECT_EQ(t.orientable, f.orientable);
  EXPECT_EQ(r.rec.orientable, f.orientable);
  EXPECT_EQ(t.components, 1u);
  EXPECT_EQ(t.non_manifold_edges, 0u);
  EXPECT_EQ(t.non_manifold_vertices, 0u);
  EXPECT_EQ(t.open_boundary_chains, 0u);
  EXPECT_EQ(t.degenerate_faces, 0u);
  EXPECT_EQ(t.duplicate_faces, 0u);
  ASSERT_TRUE(r.eval.points_used.has_value());
  EXPECT_GE(*r.eval.points_used, 0.999);
}

std::string shape_label(const ::testing::TestParamInfo<Shape>& param_info) { return std::string(shape_name(param_info.param)); }

class BlueNoise : public ::testing::TestWithParam<Shape> {};

TEST_P(BlueNoise, ExactTopologyManifoldAllPointsUsed) {
  const ShapeRun& r = run(GetParam(), 20000, Sampling::blue);
  expect_topology(r);
  // The sites at the default 3 hops suffice for every fixture: adaptive_hops does not fire.
  EXPECT_EQ(r.rec.diagnostics.hops_used, 3u);
  // Sides that are no graph edge stay rare (measured <= 0.2%; refinement starts at 2%).
  EXPECT_LE(200 * r.rec.diagnostics.long_sides, 3 * r.rec.mesh.triangle_count());
  // Holes of more than a few spacings would show here even where the 1-spacing bound is missed.
  ASSERT_TRUE(r.eval.surface_to_mesh.has_value());
  EXPECT_LE(r.eval.surface_to_mesh->max, 2.0);
  EXPECT_LE(r.eval.surface_to_mesh->p99, 0.5);
}

INSTANTIATE_TEST_SUITE_P(Shapes, BlueNoise,
                         ::testing::Values(Shape::sphere, Shape::torus, Shape::ellipsoid, Shape::disk, Shape::annulus,
                                           Shape::hemisphere, Shape::cylinder, Shape::moebius, Shape::saddle),
                         shape_label);

// Closed surfaces meet both geometric bounds.
class ClosedBounds : public ::testing::TestWithParam<Shape> {};
TEST_P(ClosedBounds, ErrorBothWays) {
  const ShapeRun& r = run(GetParam(), 20000, Sampling::blue);
  EXPECT_LE(r.eval.surface_to_mesh->max, 1.0);
  EXPECT_LE(r.eval.mesh_to_surface->max, 0.1);
  ASSERT_TRUE(r.eval.folded_faces.has_value());
  EXPECT_EQ(*r.eval.folded_faces, 0u);
}
INSTANTIATE_TEST_SUITE_P(Shapes, ClosedBounds, ::testing::Values(Shape::sphere, Shape::torus, Shape::ellipsoid),
                         shape_label);

// The region-parallel reinsertion (at the default block size it starts at 65 536 points; here
// blocks of 2000 points, 9 blocks, so most regions touch a block border): the same topology,
// points used and mesh -> surface bound as the sequential insertion, and no folded face where the
// sequential one has none.
class RegionParallel : public ::testing::TestWithParam<Shape> {};
TEST_P(RegionParallel, SameGuaranteesAsSequential) {
  const ShapeRun& r = run(GetParam(), 20000, Sampling::blue, 1, 2000);
  EXPECT_GE(r.rec.diagnostics.reinsert.regions, 8u);
  EXPECT_GT(r.rec.diagnostics.reinsert.deferred, 0u);
  expect_topology(r);
  EXPECT_LE(r.eval.mesh_to_surface->max, 0.1);
  EXPECT_LE(r.eval.surface_to_mesh->max, 2.0);
  if (r.sample.facts.boundary_loops == 0) {
    ASSERT_TRUE(r.eval.folded_faces.has_value());
    EXPECT_EQ(*r.eval.folded_faces, 0u);
  }
}
INSTANTIATE_TEST_SUITE_P(Shapes, RegionParallel, ::testing::Values(Shape::sphere, Shape::torus, Shape::disk, Shape::moebius),
                         shape_label);

// Surfaces with boundary, mesh -> surface (no triangle bridging across or beyond the boundary):
// the bound holds, seeds 1 and 2, where the boundary refinement of the reinsertion leaves no
// chord of the site mesh in place (lib/src/reinsert/reinsert_points.cpp, refine_boundary).
void expect_mesh_to_surface_within_a_tenth(Shape shape) {
  for (std::uint64_t seed : {1u, 2u}) {
    const ShapeRun& r = run(shape, 20000, Sampling::blue, seed);
    EXPECT_LE(r.eval.mesh_to_surface->max, 0.1) << "seed " << seed;
  }
}
class BoundaryMeshToSurface : public ::testing::TestWithParam<Shape> {};
TEST_P(BoundaryMeshToSurface, AtMostATenthOfASpacing) { expect_mesh_to_surface_within_a_tenth(GetParam()); }
INSTANTIATE_TEST_SUITE_P(Shapes, BoundaryMeshToSurface,
                         ::testing::Values(Shape::disk, Shape::annulus, Shape::moebius, Shape::saddle), shape_label);

// The curved rims (hemisphere, open cylinder), seeds 1 / 2, mesh -> surface max measured
// 2026-12-18: hemisphere 0.033 / 0.042, open cylinder 0.044 / 0.033 spacings (before that day's
// reinsertion change 0.033 / 0.284 and 0.167 / 0.239: on the hemisphere, seed 2, a flap of three
// triangles 10-13 spacings long folded over interior points, grown from spikes by which points far
// beyond the site mesh's front attached; on the cylinder, chords of 7-9 spacings along the rim left
// inside slivers by front points split into their triangles. Now attachments need graph edges,
// front points split the chord instead, and refine_boundary looks in the neighbours' regions too).
class BoundaryMeshToSurfaceCurvedRim : public ::testing::TestWithParam<Shape> {};
TEST_P(BoundaryMeshToSurfaceCurvedRim, AtMostATenthOfASpacing) { expect_mesh_to_surface_within_a_tenth(GetParam()); }
INSTANTIATE_TEST_SUITE_P(Shapes, BoundaryMeshToSurfaceCurvedRim, ::testing::Values(Shape::hemisphere, Shape::cylinder),
                         shape_label);

// Surfaces with boundary, surface -> mesh (no hole, and the mesh reaches the boundary curves).
// Until 2026-12-21 the max was 0.93-1.13 spacings on these six shapes, all at the boundary, and
// the sample's doing: the blue-noise sampler was not maximal at the boundary (disk, seed 2: a
// point of the rim 1.34 spacings from the nearest sample), and no mesh on these vertices reaches
// past its front. Since the sampler covers the rims (surface_sample.cpp, cover_boundary), seeds
// 1 / 2 measure disk 0.78 / 0.86, annulus 0.80 / 0.76, hemisphere 0.75 / 0.77, open cylinder
// 0.78 / 0.85, Moebius 0.84 / 0.82, saddle 0.74 / 0.84 spacings; the reconstruction is unchanged.
class BoundarySurfaceToMesh : public ::testing::TestWithParam<Shape> {};
TEST_P(BoundarySurfaceToMesh, AtMostOneSpacing) {
  for (std::uint64_t seed : {1u, 2u}) {
    const ShapeRun& r = run(GetParam(), 20000, Sampling::blue, seed);
    EXPECT_LE(r.eval.surface_to_mesh->max, 1.0) << "seed " << seed;
  }
}
INSTANTIATE_TEST_SUITE_P(Shapes, BoundarySurfaceToMesh,
                         ::testing::Values(Shape::disk, Shape::annulus, Shape::hemisphere, Shape::cylinder, Shape::moebius,
                                           Shape::saddle),
                         shape_label);

// No face folded back onto the mesh (the evaluator's folded_faces: a triangle whose normal is
// against the surface's, the mesh consistently oriented). History, seeds 1 / 2: on 2026-12-13 a
// few flaps 2-3 spacings in from the boundary (disk 2 / 5, annulus 5 / 4, hemisphere 2 / 2, open
// cylinder 9 / 2, saddle 5 / 4 of about 39 500 faces); the boundary refinement and the
// reinsertion's changes of 2026-12-14 to 12-18 brought them to disk 1 / 4, annulus 2 / 2,
// hemisphere 2 / 1, open cylinder 3 / 0, saddle 5 / 4. Since 2026-12-21 the reinsertion flips the
// edge of a folded pair where the quad's other diagonal unfolds it (unfold_edges) and peels a
// boundary triangle folded over both inner neighbours: 0 on both seeds. On seeds 3-5, not tuned
// on: 39 -> 3, all on the annulus (seeds 3 / 4: 1 / 2; on seed 4 a two-triangle flap at the inner
// rim whose outer triangle is an ear, which neither rule takes).
class BoundaryNoFold : public ::testing::TestWithParam<Shape> {};
TEST_P(BoundaryNoFold, NoFaceFoldedOverItsNeighbours) {
  for (std::uint64_t seed : {1u, 2u}) {
    const ShapeRun& r = run(GetParam(), 20000, Sampling::blue, seed);
    ASSERT_TRUE(r.eval.folded_faces.has_value());
    EXPECT_EQ(*r.eval.folded_faces, 0u) << "seed " << seed;
  }
}
INSTANTIATE_TEST_SUITE_P(Shapes, BoundaryNoFold,
                         ::testing::Values(Shape::disk, Shape::annulus, Shape::hemisphere, Shape::cylinder, Shape::saddle),
                         shape_label);

class Uniform : public ::testing::TestWithParam<Shape> {};
TEST_P(Uniform, ManifoldWithExactTopology) {
  const ShapeRun& r = run(GetParam(), 50000, Sampling::uniform);
  expect_topology(r);
}
INSTANTIATE_TEST_SUITE_P(Shapes, Uniform, ::testing::Values(Shape::sphere, Shape::disk, Shape::moebius),
                         shape_label);

// n blue-noise points of p, without the (costly) sampling radius.
SurfaceSample blue_sample(const ShapeParams& p, std::size_t n) {
  SampleOptions so;
  so.n = n;
  so.sampling = Sampling::blue;
  so.compute_sampling_radius = false;
  return sample_surface(p, so);
}

// A flat ellipsoid (1, 0.3, 0.12), 40k blue-noise points: the rim's lfs is about 2.2 spacings. At
// 3 hops a few site triangles span the rim (28 sides over 3 c max(φ), the largest 5.6; mesh ->
// surface 5.4 spacings, 16 folded faces), too few for the 2% share of long sides; since a very
// long side counts as a defect the run refines to 2 hops, where no side is long.
TEST(FlatEllipsoid, AVeryLongSideRefinesTheSubsample) {
  const ShapeParams p = normalized({Shape::ellipsoid, 1, 0.3, 0.12});
  const SurfaceSample s = blue_sample(p, 40000);
  ReconstructOptions coarse;
  coarse.adaptive_hops = false;
  const Reconstruction at3 = reconstruct(s.cloud.view(), coarse);
  EXPECT_GT(at3.diagnostics.very_long_sides, 0u);
  EXPECT_LE(50 * at3.diagnostics.long_sides, at3.mesh.triangles.size());  // the share alone misses it
  const Reconstruction r = reconstruct(s.cloud.view(), {});
  EXPECT_LT(r.diagnostics.hops_used, 3u);
  EXPECT_EQ(r.diagnostics.very_long_sides, 0u);
  EvalOptions eo;
  eo.points = s.cloud.view();
  eo.shape = p;
  const MeshEvaluation e = evaluate_mesh(r.mesh, eo);
  EXPECT_EQ(e.topology.euler_characteristic, 2);
  EXPECT_EQ(e.topology.components, 1u);
  EXPECT_EQ(e.topology.non_manifold_edges + e.topology.non_manifold_vertices, 0u);
  ASSERT_TRUE(e.mesh_to_surface.has_value());
  EXPECT_LE(e.mesh_to_surface->max, 0.5);
  ASSERT_TRUE(e.folded_faces.has_value());
  EXPECT_EQ(*e.folded_faces, 0u);
}

// Real holes a few sites across: a 20k blue-noise sphere with the points within r spacings of 7
// centres cut out. The faces stage used to fill every such loop (0 loops, no warning, for each r
// from 3 to 8: the rim sites' umbrellas span most of a hole, so its loop has too few open wedges
// to count as boundary). Now a loop whose sites' regions all hold flagged points stays open when
// its patch would cover an empty disk of more than 2.5 local spacings: the holes measure 3.4-3.8
// spacings at r = 5 and 5.5-6.0 at r = 8, the fills on area-uniform samples of 13 libcgal-demo
// meshes at most 1.9 (site_faces.cpp; with one or two rim sites unflagged, 4 spacings).
// Measured loops (of 7): r = 4: 5, r = 5: 6, r = 6, 7, 8, 10: 7.
// Below r = 4 a hole is narrower than the sites' spacing at 3 hops and the umbrellas close it
// by consensus (r = 3: 0 loops), which no fill rule sees: the known limit.
// radius: in units of the sample's spacing (blue noise), or absolute when `absolute`.
std::vector<double> sphere_with_holes(double radius, std::size_t n, Sampling sampling = Sampling::blue,
                                      bool absolute = false) {
  const ShapeParams p = normalized({Shape::sphere, 0, 0, 0});
  SampleOptions so;
  so.n = n;
  so.sampling = sampling;
  so.compute_sampling_radius = false;
  const SurfaceSample s = sample_surface(p, so);
  const double r = absolute ? radius : radius * s.spacing;
  const double c = std::sqrt(1.0 / 3.0);
  const std::vector<Eigen::Vector3d> centres = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {-1, 0, 0},
                                                {0, -1, 0}, {0, 0, -1}, {c, c, c}};
  std::vector<double> xyz;
  for (std::size_t i = 0; i < s.cloud.size(); ++i) {
    const Eigen::Vector3d x(s.cloud.xyz[3 * i], s.cloud.xyz[3 * i + 1], s.cloud.xyz[3 * i + 2]);
    bool cut = false;
    for (const Eigen::Vector3d& q : centres) cut = cut || (x - q).norm() < r;
    if (!cut) xyz.insert(xyz.end(), {x.x(), x.y(), x.z()});
  }
  return xyz;
}

void expect_seven_holes(const std::vector<double>& xyz) {
  const PointView view(xyz.data(), xyz.size() / 3);
  const Reconstruction rec = reconstruct(view, {});
  EvalOptions eo;
  eo.points = view;
  const MeshEvaluation e = evaluate_mesh(rec.mesh, eo);
  EXPECT_EQ(e.topology.boundary_loops, 7u);
  EXPECT_EQ(rec.boundary_loops.size(), 7u);
  EXPECT_EQ(e.topology.euler_characteristic, 2 - 7);
  EXPECT_EQ(e.topology.components, 1u);
  EXPECT_EQ(e.topology.non_manifold_edges + e.topology.non_manifold_vertices, 0u);
  EXPECT_GE(rec.diagnostics.faces.holes_kept_open, 1u);
  ASSERT_TRUE(e.points_used.has_value());
  EXPECT_GE(*e.points_used, 0.999);
}

TEST(SphereWithHoles, HolesSixSpacingsAcrossStayOpen) { expect_seven_holes(sphere_with_holes(6, 20000)); }
TEST(SphereWithHoles, HolesEightSpacingsAcrossStayOpen) { expect_seven_holes(sphere_with_holes(8, 20000)); }
// An area-uniform random sample, holes of the same size (0.168 = 8 blue-noise spacings of 20k
// points, 6.7 sqrt(area / n)): one or two rim sites of a hole may lack a flagged point there, so
// the loop counts through hole_empty_radius_most_flagged (measured: 2 of 7 loops with the
// all-flagged rule alone, 7 with it).
TEST(SphereWithHoles, UniformRandomSampleHolesEightSpacingsAcrossStayOpen) {
  expect_seven_holes(sphere_with_holes(0.168, 20000, Sampling::uniform, true));
}
// The rule is what keeps them open: without it (hole_empty_radius 0) every hole is filled again.
TEST(SphereWithHoles, WithoutTheEmptyDiskRuleTheHolesAreFilled) {
  const std::vector<double> xyz = sphere_with_holes(8, 20000);
  ReconstructOptions o;
  o.faces.hole_empty_radius = 0;
  const Reconstruction rec = reconstruct(PointView(xyz.data(), xyz.size() / 3), o);
  EXPECT_EQ(rec.diagnostics.faces.holes_kept_open, 0u);
  EXPECT_LT(rec.boundary_loops.size(), 7u);
}
// The limit: at r = 5 one of the seven holes is still filled (6 loops), at r = 4 two.
TEST(SphereWithHoles, DISABLED_HolesFiveSpacingsAcrossStayOpen) { expect_seven_holes(sphere_with_holes(5, 20000)); }

}  // namespace
