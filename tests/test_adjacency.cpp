// Step 5 (certified site adjacencies): witness counts against a brute-force count over all graph
// edges, certification threshold, region index, symmetry, determinism and argument checks.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <numbers>
#include <vector>

#include <tbb/global_control.h>

#include "lfsrecon/adjacency/site_adjacency.hpp"
#include "lfsrecon/faces/mesh_ops.hpp"
#include "lfsrecon/faces/site_faces.hpp"
#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/graph/csr_graph.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"

#include "helpers/meshing_fixtures.hpp"
// ---- end of test helpers ----

namespace {
using lfsrecon::index_t;

std::map<std::pair<index_t, index_t>, std::uint32_t> brute_witnesses(const lfsrecon::CsrGraph& g,
                                                                     const std::vector<index_t>& owner) {
  std::map<std::pair<index_t, index_t>, std::uint32_t> w;
  for (std::size_t u = 0; u < g.vertex_count(); ++u)
    for (const index_t v : g.neighbours_of(u))
      if (u < v && owner[u] != owner[v] && owner[u] != lfsrecon::invalid_index && owner[v] != lfsrecon::invalid_index)
        ++w[{std::min(owner[u], owner[v]), std::max(owner[u], owner[v])}];
  return w;
}

TEST(SiteAdjacency, HexLatticeMatchesBruteForce) {
  const mt::Sample s = mt::planar_disk(1.0, 0.05, 0.0);
  const auto g = mt::radius_graph(s, 1.05 * 0.05);  // exactly the 6 lattice neighbours
  const auto r = mt::regions(g, 2);
  const auto adj = lfsrecon::site_adjacency(g, r.sites, r.owner);
  lfsrecon::validate_csr(adj.graph);
  const auto brute = brute_witnesses(g, r.owner);
  EXPECT_EQ(adj.diagnostics.certified_pairs, brute.size());
  EXPECT_EQ(adj.diagnostics.witnessed_pairs, brute.size());
  std::size_t total = 0;
  for (const auto& [pair, w] : brute) total += w;
  EXPECT_EQ(adj.diagnostics.witness_edges, total);
  for (std::size_t a = 0; a < adj.sites.size(); ++a)
    for (std::size_t k = adj.graph.offsets[a]; k < adj.graph.offsets[a + 1]; ++k) {
      const index_t pa = adj.sites[a], pb = adj.sites[adj.graph.neighbours[k]];
      const auto it = brute.find({std::min(pa, pb), std::max(pa, pb)});
      ASSERT_NE(it, brute.end());
      EXPECT_EQ(adj.witnesses[k], it->second);
      EXPECT_EQ(adj.find(static_cast<index_t>(a), adj.graph.neighbours[k]), k);
    }
  // In a hexagonal lattice with 2-hop regions every site has at least 3 neighbours, mean about 6.
  const double mean = 2.0 * static_cast<double>(adj.graph.edge_count()) / static_cast<double>(adj.sites.size());
  EXPECT_GT(mean, 4.5);
  EXPECT_LT(mean, 8.0);
}

TEST(SiteAdjacency, RegionIndexListsEveryOwnedPoint) {
  const mt::Sample s = mt::planar_disk(0.6, 0.05, 0.3);
  const auto g = mt::radius_graph(s, 0.08);
  const auto r = mt::regions(g, 3);
  const auto adj = lfsrecon::site_adjacency(g, r.sites, r.owner);
  ASSERT_EQ(adj.region_offsets.size(), adj.sites.size() + 1);
  EXPECT_EQ(adj.region_points.size(), s.size());
  for (std::size_t i = 0; i < adj.sites.size(); ++i) {
    bool has_site = false;
    for (std::size_t k = adj.region_offsets[i]; k < adj.region_offsets[i + 1]; ++k) {
      EXPECT_EQ(r.owner[adj.region_points[k]], adj.sites[i]);
      if (k > adj.region_offsets[i]) {
        EXPECT_LT(adj.region_points[k - 1], adj.region_points[k]);
      }
      has_site |= adj.region_points[k] == adj.sites[i];
    }
    EXPECT_TRUE(has_site);
  }
}

TEST(SiteAdjacency, WitnessThresholdFilters) {
  const mt::Sample s = mt::planar_disk(1.0, 0.05, 0.3);
  const auto g = mt::radius_graph(s, 0.08);
  const auto r = mt::regions(g, 3);
  const auto all = lfsrecon::site_adjacency(g, r.sites, r.owner, {1});
  const auto strict = lfsrecon::site_adjacency(g, r.sites, r.owner, {3});
  const auto brute = brute_witnesses(g, r.owner);
  std::size_t strong = 0;
  for (const auto& [pair, w] : brute) strong += w >= 3;
  EXPECT_EQ(strict.diagnostics.certified_pairs, strong);
  EXPECT_EQ(strict.diagnostics.witnessed_pairs, brute.size());
  EXPECT_LT(strict.graph.edge_count(), all.graph.edge_count());
  lfsrecon::validate_csr(strict.graph);
  for (const auto w : strict.witnesses) EXPECT_GE(w, 3u);
}

TEST(SiteAdjacency, DeterministicForAnyThreadCount) {
  const mt::Sample s = mt::sphere(4000);
  const auto g = mt::radius_graph(s, 0.1);
  const auto r = mt::regions(g, 3);
  std::vector<lfsrecon::SiteAdjacency> res;
  for (int threads : {1, 2, 8}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
    res.push_back(lfsrecon::site_adjacency(g, r.sites, r.owner));
  }
  for (int i = 1; i < 3; ++i) {
    EXPECT_EQ(res[0].graph.offsets, res[i].graph.offsets);
    EXPECT_EQ(res[0].graph.neighbours, res[i].graph.neighbours);
    EXPECT_EQ(res[0].witnesses, res[i].witnesses);
  }
}

TEST(SiteAdjacency, UnownedPointsAreIgnored) {
  const mt::Sample s = mt::planar_disk(0.4, 0.05, 0.0);
  const auto g = mt::radius_graph(s, 0.06);
  auto r = mt::regions(g, 2);
  std::size_t dropped = 0;
  for (std::size_t v = 0; v < r.owner.size(); v += 7)
    if (r.owner[v] != v) r.owner[v] = lfsrecon::invalid_index, ++dropped;
  const auto adj = lfsrecon::site_adjacency(g, r.sites, r.owner);
  EXPECT_EQ(adj.diagnostics.unowned_points, dropped);
  EXPECT_EQ(adj.diagnostics.certified_pairs, brute_witnesses(g, r.owner).size());
}

TEST(SiteAdjacency, RejectsInconsistentInput) {
  const mt::Sample s = mt::planar_disk(0.3, 0.05, 0.0);
  const auto g = mt::radius_graph(s, 0.06);
  auto r = mt::regions(g, 2);
  std::vector<index_t> short_owner(r.owner.begin(), r.owner.end() - 1);
  EXPECT_THROW(lfsrecon::site_adjacency(g, r.sites, short_owner), lfsrecon::Error);
  std::vector<index_t> twice = r.sites;
  twice.push_back(r.sites[0]);
  EXPECT_THROW(lfsrecon::site_adjacency(g, twice, r.owner), lfsrecon::Error);
  auto bad_owner = r.owner;
  for (std::size_t v = 0; v < bad_owner.size(); ++v)
    if (std::find(r.sites.begin(), r.sites.end(), static_cast<index_t>(v)) == r.sites.end()) {
      bad_owner[0] = static_cast<index_t>(v);
      break;
    }
  EXPECT_THROW(lfsrecon::site_adjacency(g, r.sites, bad_owner), lfsrecon::Error);
  EXPECT_THROW(lfsrecon::site_adjacency(g, r.sites, r.owner, {0}), lfsrecon::Error);
}

}  // namespace
