// Real scans (issue 5 §4): the Stanford bunny (the vertices of data/meshes/bunny00.off, a closed
// genus-0 mesh of 37 706 vertices) and the kitten (data/points_3/kitten.xyz, 5 210 points) from
// Debian's libcgal-demo data. Each reconstruction must be manifold, use every point and have one
// component; the bunny must have as many boundary loops as its source mesh (counted here from the
// source's faces) and lie within 1 spacing of it both ways; the kitten must be closed with genus 1.
//
// Data: the folder named by LFSRECON_SCAN_DATA (default /tmp/cgal/data), holding
// meshes/bunny00.off, points_3/kitten.xyz and points_3/sphere_20k.xyz (a noisy sphere scan);
// `tools/fetch_scan_data.sh` puts them there. Without the data every test FAILS saying so, unless LFSRECON_SCAN_DATA=skip (then they are skipped).
// Each scan is reconstructed once per option set and shared by the tests (about 8 s in Release).
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <compare>
#include <map>
#include <memory>
#include <string>

#include <tbb/task_arena.h>

#include "lfsrecon/eval/evaluate.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"
#include "lfsrecon/mesh/reconstruct.hpp"

namespace {
using namespace lfsrecon;

std::string data_dir() {
  const char* env = std::getenv("LFSRECON_SCAN_DATA");
  return env && *env ? std::string(env) : std::string("/tmp/cgal/data");
}
bool skip_requested() { return data_dir() == "skip"; }
std::string bunny_path() { return data_dir() + "/meshes/bunny00.off"; }
std::string kitten_path() { return data_dir() + "/points_3/kitten.xyz"; }
std::string noisy_sphere_path() { return data_dir() + "/points_3/sphere_20k.xyz"; }

std::string missing_data_message(const std::string& path) {
  return "scan data missing: " + path +
         " not found. Fetch it with `tools/fetch_scan_data.sh " + data_dir() +
         "` (apt-get download libcgal-demo, extracts meshes/bunny00.off, points_3/kitten.xyz and "
         "points_3/sphere_20k.xyz), or point "
         "LFSRECON_SCAN_DATA at a folder holding them, or set LFSRECON_SCAN_DATA=skip to skip these tests.";
}

// Skips (LFSRECON_SCAN_DATA=skip) or fails (data missing) the calling test.
#define REQUIRE_SCAN(path)                                                         \
  do {                                                                             \
    if (skip_requested()) GTEST_SKIP() << "LFSRECON_SCAN_DATA=skip";               \
    if (!std::filesystem::exists(path)) FAIL() << missing_data_message(path);      \
  } while (0)

struct ScanRun {
  PointCloud cloud;
  TriangleMesh source;        ///< bunny: the source mesh; kitten: empty
  MeshTopology source_topology;
  Reconstruction rec;
  MeshEvaluation eval;
};

// Default options, or (stages_only) the stages from the subsample on in isolation: a finer
// subsample and no outlier removal (it changes what the later stages see).
struct Variant {
  unsigned hops = 0;  ///< 0: the default
  bool outliers = true;
  auto operator<=>(const Variant&) const = default;
};
constexpr Variant kDefault{};
constexpr Variant kFine{1, false};

// One reconstruction per (file, variant), kept for the whole process.
const ScanRun& scan(const std::string& path, bool with_source, Variant variant) {
  static std::map<std::pair<std::string, Variant>, std::unique_ptr<ScanRun>> cache;
  auto& slot = cache[{path, variant}];
  if (!slot) {
    auto r = std::make_unique<ScanRun>();
    r->cloud = read_point_cloud(path).cloud;
    ReconstructOptions options;
    if (variant.hops != 0) options.hops = variant.hops;
    options.clean.outliers.enabled = variant.outliers;
    r->rec = reconstruct(r->cloud.view(), options);
    EvalOptions eo;
    eo.points = r->cloud.view();
    if (with_source) {
      r->source = read_mesh(path);
      r->source_topology = mesh_topology(r->source);
      eo.reference_mesh = &r->source;
    }
    r->eval = evaluate_mesh(r->rec.mesh, eo);
    slot = std::move(r);
  }
  return *slot;
}

const ScanRun& bunny(Variant v = kDefault) { return scan(bunny_path(), true, v); }
const ScanRun& kitten(Variant v = kDefault) { return scan(kitten_path(), false, v); }

void expect_manifold(const ScanRun& r) {
  const MeshTopology& t = r.eval.topology;
  EXPECT_GT(t.faces, 0u);
  EXPECT_EQ(t.non_manifold_edges, 0u);
  EXPECT_EQ(t.non_manifold_vertices, 0u);
  EXPECT_EQ(t.open_boundary_chains, 0u);
  EXPECT_EQ(t.degenerate_faces, 0u);
  EXPECT_EQ(t.duplicate_faces, 0u);
  EXPECT_TRUE(t.consistently_oriented);
}

void expect_all_points_one_component(const ScanRun& r) {
  ASSERT_TRUE(r.eval.points_used.has_value());
  EXPECT_EQ(r.rec.diagnostics.unused, 0u);
  EXPECT_EQ(*r.eval.points_used, 1.0) << r.rec.diagnostics.unused << " of " << r.cloud.size() << " points unused";
  EXPECT_EQ(r.eval.topology.components, 1u);
}

void expect_like_source(const ScanRun& r) {
  EXPECT_EQ(r.eval.topology.boundary_loops, r.source_topology.boundary_loops);
  EXPECT_EQ(r.rec.boundary_loops.size(), r.source_topology.boundary_loops);
  EXPECT_EQ(r.eval.topology.euler_characteristic, r.source_topology.euler_characteristic);
}

void expect_within_one_spacing(const ScanRun& r) {
  ASSERT_TRUE(r.eval.mesh_to_surface.has_value());
  ASSERT_TRUE(r.eval.surface_to_mesh.has_value());
  EXPECT_LE(r.eval.mesh_to_surface->max, 1.0);
  EXPECT_LE(r.eval.surface_to_mesh->max, 1.0);
}

void expect_closed_genus_one(const ScanRun& r) {
  const MeshTopology& t = r.eval.topology;
  EXPECT_EQ(t.boundary_edges, 0u);
  EXPECT_EQ(t.boundary_loops, 0u);
  EXPECT_TRUE(r.rec.boundary_loops.empty());
  EXPECT_TRUE(t.orientable);
  EXPECT_EQ(t.components, 1u);
  EXPECT_EQ(t.euler_characteristic, 0) << "closed orientable genus g has chi = 2 - 2g";
}

TEST(ScanData, Present) {
  if (skip_requested()) GTEST_SKIP() << "LFSRECON_SCAN_DATA=skip";
  for (const std::string& p : {bunny_path(), kitten_path(), noisy_sphere_path()})
    EXPECT_TRUE(std::filesystem::exists(p)) << missing_data_message(p);
}

// The source mesh is what the bunny's topology is judged against: check it is what we think.
TEST(ScanData, BunnySourceIsClosedGenusZero) {
  REQUIRE_SCAN(bunny_path());
  const ScanRun& r = bunny();
  EXPECT_EQ(r.cloud.size(), r.source.vertex_count());
  EXPECT_EQ(r.source_topology.boundary_loops, 0u);
  EXPECT_EQ(r.source_topology.components, 1u);
  EXPECT_EQ(r.source_topology.euler_characteristic, 2);
  EXPECT_EQ(r.source_topology.isolated_vertices, 0u);
}

TEST(Bunny, Manifold) {
  REQUIRE_SCAN(bunny_path());
  expect_manifold(bunny());
}

// A clean scan has no outliers, whatever its density steps (bunny00 is a mesh's vertex set with a
// coarsely filled bottom and dense ears; the kitten is a raw point set).
TEST(Bunny, NoPointTakenForAnOutlierOrDuplicate) {
  REQUIRE_SCAN(bunny_path());
  EXPECT_EQ(bunny().rec.diagnostics.outliers, 0u);
  EXPECT_EQ(bunny().rec.diagnostics.duplicates, 0u);
}
TEST(Kitten, NoPointTakenForAnOutlierOrDuplicate) {
  REQUIRE_SCAN(kitten_path());
  EXPECT_EQ(kitten().rec.diagnostics.outliers, 0u);
  EXPECT_EQ(kitten().rec.diagnostics.duplicates, 0u);
}

// The default run lowers the subsample (adaptive_hops, see OneComponentWithTheSourceMeshsTopology)
// and comes out closed, one component, chi 2 like the source. The result's warnings (reconstruct.hpp, result_warnings) stay silent on both scans, whose
// meshes are right; a warning here would be a false alarm users learn to ignore.
TEST(Bunny, NoWarnings) {
  REQUIRE_SCAN(bunny_path());
  EXPECT_TRUE(bunny().rec.warnings.empty()) << bunny().rec.warnings.front();
}
TEST(Kitten, NoWarnings) {
  REQUIRE_SCAN(kitten_path());
  EXPECT_TRUE(kitten().rec.warnings.empty()) << kitten().rec.warnings.front();
}

// The default run lowers the subsample to 1 hop: at 3 hops the faces stage reports the sites too
// sparse for the ears, and at 2 hops 2 triangle sides at the left ear's tip are more than three
// times the graph's reach (very_long_sides; until 2026-12-21 the 2-hop mesh was kept).
TEST(Bunny, OneComponentWithTheSourceMeshsTopology) {
  REQUIRE_SCAN(bunny_path());
  const ScanRun& r = bunny();
  EXPECT_EQ(r.rec.diagnostics.hops_used, 1u);
  EXPECT_EQ(r.eval.topology.components, 1u);
  expect_like_source(r);
}

// Every point is used since the reinsertion walks from a second start (the nearest inserted
// graph neighbour) before it clamps or gives up: 2 of 37 706 points were unused before (the
// start one hop nearer their site lay 9 and 2.4 spacings away, on the coarse bottom and at an ear
// tip; the walk from it failed and the search around it did not reach them).
TEST(Bunny, AllPointsUsedOneComponent) {
  REQUIRE_SCAN(bunny_path());
  expect_all_points_one_component(bunny());
}
// Measured 2026-12-21 with the default options (1 hop, see above): mesh -> source max 0.20
// spacings, source -> mesh 0.081, as FineSubsample below. History: the default run kept the 2-hop
// mesh, 1.77 spacings off (14 triangles more than 1 spacing off, 12 at the left ear's tip, which
// is 2.4-3.6 spacings thick while the sites are 5-10 apart): point 13144 (back face) has phi 1.6
// spacings, so its graph edges crossed the ear to the front face and the reinsertion put front
// points onto the back face (triangle (32594, 13144, 20729) 1.77 off), and the site triangles
// wrapping the tip were up to 1.3 spacings off it. Since a side over three times the graph's reach
// counts as a defect (two at that tip), the run refines to 1 hop. Before the faces stage flipped
// chords the umbrellas chose over a strongly certified pair (site_faces.cpp,
// flip_uncertified_edges) it was 2.45; before the outlier test was made robust to density steps
// the clean stage took 550 of these points for outliers (6 components); before adaptive_hops, at 3
// hops: 2 components, 2 loops, mesh -> source 8.14.
TEST(Bunny, WithinOneSpacingOfSourceMesh) {
  REQUIRE_SCAN(bunny_path());
  expect_within_one_spacing(bunny());
}

TEST(Kitten, ManifoldAllPointsUsedOneComponent) {
  REQUIRE_SCAN(kitten_path());
  const ScanRun& r = kitten();
  expect_manifold(r);
  expect_all_points_one_component(r);
}

// The default run lowers the subsample to 1 hop (at 3 hops the faces stage finds an interior
// loop where the handle is: certified neighbours 0.067 apart with normals 158 degrees apart) and
// comes out closed with genus 1.
TEST(Kitten, ClosedGenusOne) {
  REQUIRE_SCAN(kitten_path());
  EXPECT_EQ(kitten().rec.diagnostics.hops_used, 1u);
  expect_closed_genus_one(kitten());
}

// With a subsample fine enough for the ears and the tail (hops 1; outlier removal off, so that
// only the subsample differs from the default run's input to the later stages) the stages after
// the subsample give the required topology on both scans: this pins where the default run loses it.
TEST(FineSubsample, BunnyClosedOneComponentAllPointsUsed) {
  REQUIRE_SCAN(bunny_path());
  const ScanRun& r = bunny(kFine);
  expect_manifold(r);
  expect_all_points_one_component(r);
  expect_like_source(r);
}
// Measured 2026-12-21 (hops 1, no outlier removal): mesh -> source max 0.20 spacings, p99 ~ 1e-14
// (the mesh is the source's triangulation except a few triangles), source -> mesh 0.081; the same
// with and without the faces stage's chord flips. (2026-12-14, with the reinsertion of then: 1.54,
// at the ear tip around vertex 13170.)
TEST(FineSubsample, BunnyWithinOneSpacingOfSourceMesh) {
  REQUIRE_SCAN(bunny_path());
  expect_within_one_spacing(bunny(kFine));
}
TEST(FineSubsample, KittenClosedGenusOneAllPointsUsed) {
  REQUIRE_SCAN(kitten_path());
  const ScanRun& r = kitten(kFine);
  expect_manifold(r);
  expect_all_points_one_component(r);
  expect_closed_genus_one(r);
}

// A noisy scan (points_3/sphere_20k.xyz: 21 000 points of a unit sphere, radial noise sigma 0.041,
// 1.7 mean spacings; measured 2026-12-21): at 1 hop the mesh falls apart (measured 2026-12-21: 108 components, 83 loops; the
// graph joins them all: split_components 107, unflagged_loops 83), at 3 hops it is one component
// with 2 loops. The default run, which refines from 3 hops down while a round shows defects,
// used to keep the 1-hop mesh as the last; it now keeps the round with the fewest defects (at
// most half of the finer one's, and no more than 0.5% more points unused), and still warns.
TEST(NoisySphereScan, AdaptiveRunKeepsTheRoundWithFewerDefects) {
  REQUIRE_SCAN(noisy_sphere_path());
  const ScanRun& fine = scan(noisy_sphere_path(), false, Variant{1, true});
  const ScanRun& r = scan(noisy_sphere_path(), false, kDefault);
  expect_manifold(r);
  const auto defects = [](const ScanRun& x) {
    return x.rec.diagnostics.split_components + x.rec.diagnostics.unflagged_loops;
  };
  EXPECT_GT(defects(fine), 20u) << "the 1-hop mesh is no longer broken: pick a harder scan";
  EXPECT_LE(2 * defects(r), defects(fine));
  EXPECT_EQ(r.eval.topology.components, 1u);
  EXPECT_LE(r.eval.topology.boundary_loops, 2u);
  EXPECT_GT(r.rec.diagnostics.hops_used, 1u);
  EXPECT_LE(r.rec.diagnostics.unused, fine.rec.diagnostics.unused + r.cloud.size() / 200);
  // What is left is warned of: the loops have no boundary flags.
  bool warned = false;
  for (const std::string& w : r.rec.warnings) warned = warned || w.find("unflagged_loops") != std::string::npos;
  EXPECT_EQ(warned, r.rec.diagnostics.unflagged_loops > 0);
}

// The rounds the choice above runs (finished coarser rounds, the kept one again) give the same
// mesh on one thread as on the default pool.
TEST(NoisySphereScan, SameMeshOnOneThread) {
  REQUIRE_SCAN(noisy_sphere_path());
  const ScanRun& r = scan(noisy_sphere_path(), false, kDefault);
  Reconstruction one;
  tbb::task_arena arena(1);
  arena.execute([&] { one = reconstruct(r.cloud.view()); });
  EXPECT_EQ(one.diagnostics.hops_used, r.rec.diagnostics.hops_used);
  EXPECT_EQ(one.mesh.triangles, r.rec.mesh.triangles);
  EXPECT_EQ(one.boundary_loops, r.rec.boundary_loops);
}

}  // namespace
