// The memory-saving paths of the pipeline give the same results as the full ones: the graph from
// kNN rows without their distances (reconstruct frees them after φ) equals the graph from the full
// kNN result, for every edge rule and at 1 and 2 threads; reconstruct on an input with non-finite
// points (the path with index maps back to the input) equals reconstruct on the finite points,
// relabelled; reconstruct on a handed-over vector (freed before the kNN stage) equals reconstruct
// on a view of the same points, vertices included bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include <tbb/global_control.h>

#include "lfsrecon/graph/neighbourhood_graph.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/lfs/estimate_lfs.hpp"
#include "lfsrecon/mesh/reconstruct.hpp"
#include "lfsrecon/sample/surface_sample.hpp"

namespace {
using namespace lfsrecon;

SurfaceSample torus_sample(std::size_t n, Sampling sampling) {
  ShapeParams shape;
  shape.shape = Shape::torus;
  SampleOptions o;
  o.n = n;
  o.sampling = sampling;
  o.compute_sampling_radius = false;
  o.seed = 7;
  return sample_surface(shape, o);
}

TEST(Memory, GraphWithoutKnnDistancesIsTheSame) {
  // Uniform random: irregular spacing, so many balls need the search and the reach shortcut matters.
  const SurfaceSample s = torus_sample(6000, Sampling::uniform);
  const PointView pts = s.cloud.view();
  const KnnResult knn = all_knn(pts, {});
  const LfsResult lfs = estimate_lfs(pts, knn);
  std::vector<double> phi = lfs.phi;
  for (double& p : phi)
    if (!std::isfinite(p)) p = 0.0;
  KnnResult rows = knn;
  rows.dist2.clear();
  rows.dist2.shrink_to_fit();
  for (const EdgeRule rule : {EdgeRule::max, EdgeRule::min, EdgeRule::mutual})
    for (const double c : {1.0, 2.5, 4.0})
      for (const int threads : {1, 2}) {
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
        NeighbourhoodGraphOptions o;
        o.rule = rule;
        o.c = c;
        const NeighbourhoodGraph full = neighbourhood_graph(pts, phi, &knn, o);
        const NeighbourhoodGraph lean = neighbourhood_graph(pts, phi, &rows, o);
        EXPECT_GT(full.graph.edge_count(), 0u);
        EXPECT_EQ(full.graph.offsets, lean.graph.offsets) << "rule " << static_cast<int>(rule) << " c " << c;
        EXPECT_EQ(full.graph.neighbours, lean.graph.neighbours) << "rule " << static_cast<int>(rule) << " c " << c;
        EXPECT_EQ(full.diagnostics.queries_from_tree, lean.diagnostics.queries_from_tree);
      }
}

TEST(Memory, GraphRejectsDistancesOfTheWrongSize) {
  const SurfaceSample s = torus_sample(500, Sampling::uniform);
  const PointView pts = s.cloud.view();
  KnnResult knn = all_knn(pts, {});
  const std::vector<double> phi(pts.size(), 0.01);
  knn.dist2.resize(knn.dist2.size() - 1);
  EXPECT_THROW(neighbourhood_graph(pts, phi, &knn), Error);
}

TEST(Memory, NonFiniteInputMapsBackToTheFinitePointsResult) {
  const SurfaceSample s = torus_sample(4000, Sampling::blue);
  const std::size_t n = s.cloud.size();
  // Every 97th input slot a NaN or inf point in front of the real one.
  std::vector<double> xyz;
  std::vector<index_t> input_of;  // finite point j -> index in the padded input
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  std::size_t padded = 0;
  for (std::size_t j = 0; j < n; ++j) {
    if (j % 97 == 3) {
      xyz.insert(xyz.end(), {j % 2 ? nan : 0.5, 0.25, j % 2 ? 0.0 : inf});
      ++padded;
    }
    input_of.push_back(static_cast<index_t>(xyz.size() / 3));
    xyz.insert(xyz.end(), {s.cloud.xyz[3 * j], s.cloud.xyz[3 * j + 1], s.cloud.xyz[3 * j + 2]});
  }
  const Reconstruction ref = reconstruct(s.cloud.view());
  const Reconstruction r = reconstruct(PointView(xyz.data(), xyz.size() / 3));
  ASSERT_GT(ref.mesh.triangles.size(), 0u);
  EXPECT_EQ(r.diagnostics.non_finite, padded);
  EXPECT_EQ(r.diagnostics.unused, ref.diagnostics.unused + padded);
  ASSERT_EQ(r.mesh.triangles.size(), ref.mesh.triangles.size());
  for (std::size_t t = 0; t < ref.mesh.triangles.size(); ++t) ASSERT_EQ(r.mesh.triangles[t], input_of[ref.mesh.triangles[t]]) << t;
  ASSERT_EQ(r.boundary_loops.size(), ref.boundary_loops.size());
  ASSERT_EQ(r.mesh.vertices.size(), xyz.size());
  for (std::size_t i = 0; i < xyz.size(); ++i)
    if (std::isfinite(xyz[i])) {
      EXPECT_EQ(r.mesh.vertices[i], xyz[i]);
    }
  std::vector<char> finite(xyz.size() / 3, 0);
  for (std::size_t j = 0; j < n; ++j) {
    const index_t i = input_of[j];
    finite[i] = 1;
    if (std::isnan(ref.phi[j])) {
      EXPECT_TRUE(std::isnan(r.phi[i]));
    } else {
      EXPECT_EQ(r.phi[i], ref.phi[j]);
    }
    for (int d = 0; d < 3; ++d) EXPECT_EQ(r.normals[3 * i + d], ref.normals[3 * j + d]);
    EXPECT_EQ(r.is_boundary[i], ref.is_boundary[j]);
  }
  for (std::size_t i = 0; i < finite.size(); ++i)
    if (!finite[i]) {
      EXPECT_TRUE(std::isnan(r.phi[i])) << i;
      EXPECT_EQ(r.is_boundary[i], 0) << i;
    }
  // Excluded: the padding plus the reference's own exclusions, relabelled, ascending.
  std::vector<index_t> expected;
  for (std::size_t i = 0; i < finite.size(); ++i)
    if (!finite[i]) expected.push_back(static_cast<index_t>(i));
  for (const index_t j : ref.excluded) expected.push_back(input_of[j]);
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(r.excluded, expected);
}

// The handed-over input: the same result as the view, whatever path the working copy takes -
// spatial order or not, non-finite points, duplicates (the cleaning's copy replaces the working
// one), an extreme scale (a scaled copy) and too few points (the early exit).
void expect_handed_over_equals_view(const std::vector<double>& xyz, const ReconstructOptions& o) {
  const Reconstruction ref = reconstruct(PointView(xyz.data(), xyz.size() / 3), o);
  std::vector<double> given = xyz;
  const Reconstruction r = reconstruct(std::move(given), o);
  EXPECT_TRUE(given.empty());
  ASSERT_EQ(r.mesh.vertices.size(), xyz.size());
  EXPECT_EQ(std::memcmp(r.mesh.vertices.data(), xyz.data(), xyz.size() * sizeof(double)), 0) << "vertices differ";
  EXPECT_EQ(r.mesh.triangles, ref.mesh.triangles);
  EXPECT_EQ(r.boundary_loops, ref.boundary_loops);
  EXPECT_EQ(r.excluded, ref.excluded);
  ASSERT_EQ(r.phi.size(), ref.phi.size());
  EXPECT_EQ(std::memcmp(r.phi.data(), ref.phi.data(), r.phi.size() * sizeof(double)), 0) << "phi differs";
  EXPECT_EQ(r.normals, ref.normals);
  EXPECT_EQ(r.is_boundary, ref.is_boundary);
  EXPECT_EQ(r.diagnostics.unused, ref.diagnostics.unused);
  EXPECT_EQ(r.diagnostics.duplicates, ref.diagnostics.duplicates);
}

TEST(Memory, HandedOverInputGivesTheViewsResult) {
  const SurfaceSample s = torus_sample(3000, Sampling::blue);
  const std::vector<double>& base = s.cloud.xyz;
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  std::vector<double> padded = base;  // non-finite points among the real ones
  for (std::size_t i = 5; i < padded.size() / 3; i += 211) padded[3 * i + 1] = i % 2 ? nan : -inf;
  std::vector<double> doubled = base;  // every 50th point twice
  for (std::size_t i = 0; i < base.size() / 3; i += 50) doubled.insert(doubled.end(), base.begin() + 3 * i, base.begin() + 3 * i + 3);
  std::vector<double> tiny = padded;  // a working scale of 2^-1000 or so
  for (double& v : tiny) v = std::ldexp(v, -1000);
  const std::vector<double> two(base.begin(), base.begin() + 6);
  for (const bool reorder : {true, false}) {
    ReconstructOptions o;
    o.reorder_spatially = reorder;
    SCOPED_TRACE(reorder ? "spatial order" : "input order");
    {
      SCOPED_TRACE("plain");
      expect_handed_over_equals_view(base, o);
    }
    {
      SCOPED_TRACE("non-finite");
      expect_handed_over_equals_view(padded, o);
    }
    {
      SCOPED_TRACE("duplicates");
      expect_handed_over_equals_view(doubled, o);
    }
    {
      SCOPED_TRACE("extreme scale");
      expect_handed_over_equals_view(tiny, o);
    }
    {
      SCOPED_TRACE("two points");
      expect_handed_over_equals_view(two, o);
    }
  }
  std::vector<double> ragged(7, 0.0);
  EXPECT_THROW(reconstruct(std::move(ragged)), Error);
  EXPECT_TRUE(ragged.empty());
  ReconstructOptions bad_k;
  bad_k.knn.k = 1;
  for (const bool reorder : {true, false}) {
    bad_k.reorder_spatially = reorder;
    std::vector<double> given = base;
    EXPECT_THROW(reconstruct(std::move(given), bad_k), Error);
    EXPECT_TRUE(given.empty()) << "handed over, kept after an error (reorder " << reorder << ")";
  }
}

}  // namespace
