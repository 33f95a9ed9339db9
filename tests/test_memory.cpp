// The memory-saving paths of the pipeline give the same results as the full ones: the graph from
// kNN rows without their distances (reconstruct frees them after φ) equals the graph from the full
// kNN result, for every edge rule and at 1 and 2 threads; reconstruct on an input with non-finite
// points (the path with index maps back to the input) equals reconstruct on the finite points,
// relabelled.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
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

}  // namespace
