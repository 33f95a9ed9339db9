// Tests for step 3 (maximal k-hop-stable subsample): the defining properties checked by BFS, the
// parallel version equal to the sequential greedy on random and geometric graphs for k = 1..5 and
// 1/2/8 threads, agreement with a naive all-pairs greedy, components/isolated vertices, priorities
// (custom, tied, coordinate-based shuffle invariance) and bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <string>
#include <cmath>
#include <numeric>
#include <random>
#include <utility>
#include <vector>

#include <tbb/global_control.h>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/graph/csr_graph.hpp"
#include "lfsrecon/graph/neighbourhood_graph.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"

namespace {
using namespace lfsrecon;

CsrGraph random_graph(std::size_t n, std::size_t m, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<index_t> pick(0, static_cast<index_t>(n - 1));
  std::vector<std::pair<index_t, index_t>> edges(m);
  for (auto& e : edges) e = {pick(rng), pick(rng)};
  return make_undirected_csr(n, edges);
}

std::vector<double> planar_points(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> xyz(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    xyz[3 * i] = u(rng);
    xyz[3 * i + 1] = u(rng);
    xyz[3 * i + 2] = 0.25 * xyz[3 * i];
  }
  return xyz;
}

CsrGraph geometric_graph(const std::vector<double>& xyz) {
  const std::size_t n = xyz.size() / 3;
  const std::vector<double> phi(n, 0.6 / std::sqrt(static_cast<double>(n)));
  return neighbourhood_graph(PointView(xyz.data(), n), phi, nullptr).graph;
}

// Hop distances from `source`, capped: entries beyond `cap` stay at cap + 1.
std::vector<unsigned> bfs_hops(const CsrGraph& g, std::size_t source, unsigned cap) {
  std::vector<unsigned> hop(g.vertex_count(), cap + 1);
  std::vector<index_t> queue = {static_cast<index_t>(source)};
  hop[source] = 0;
  for (std::size_t h = 0; h < queue.size(); ++h) {
    const index_t v = queue[h];
    if (hop[v] == cap) continue;
    for (const index_t u : g.neighbours_of(v)) {
      if (hop[u] > hop[v] + 1) {
        hop[u] = hop[v] + 1;
        queue.push_back(u);
      }
    }
  }
  return hop;
}

void expect_k_hop_stable(const CsrGraph& g, const SubsampleResult& r, unsigned k) {
  const std::size_t n = g.vertex_count();
  ASSERT_EQ(r.is_site.size(), n);
  ASSERT_TRUE(std::is_sorted(r.sites.begin(), r.sites.end()));
  EXPECT_EQ(r.diagnostics.sites, r.sites.size());
  for (const index_t s : r.sites) ASSERT_EQ(r.is_site[s], 1);
  EXPECT_EQ(static_cast<std::size_t>(std::count(r.is_site.begin(), r.is_site.end(), 1)), r.sites.size());
  // Stable: no other site within k hops of a site.
  for (const index_t s : r.sites) {
    const auto hop = bfs_hops(g, s, k);
    for (const index_t t : r.sites) {
      if (t != s) {
        ASSERT_GT(hop[t], k) << "sites " << s << " and " << t << " are within " << k << " hops";
      }
    }
  }
  // Maximal: every vertex within k hops of some site (multi-source BFS).
  std::vector<unsigned> hop(n, k + 1);
  std::vector<index_t> queue(r.sites.begin(), r.sites.end());
  for (const index_t s : r.sites) hop[s] = 0;
  for (std::size_t h = 0; h < queue.size(); ++h) {
    const index_t v = queue[h];
    if (hop[v] == k) continue;
    for (const index_t u : g.neighbours_of(v)) {
      if (hop[u] > hop[v] + 1) {
        hop[u] = hop[v] + 1;
        queue.push_back(u);
      }
    }
  }
  for (std::size_t v = 0; v < n; ++v) ASSERT_LE(hop[v], k) << "vertex " << v << " is not covered";
}

void expect_same(const SubsampleResult& a, const SubsampleResult& b) {
  EXPECT_EQ(a.sites, b.sites);
  EXPECT_EQ(a.is_site, b.is_site);
  EXPECT_EQ(a.diagnostics.sites, b.diagnostics.sites);
  EXPECT_EQ(a.diagnostics.isolated_sites, b.diagnostics.isolated_sites);
}

TEST(HopStableSubsample, ParallelEqualsSequentialForAllHopsAndThreads) {
  const auto xyz = planar_points(5000, 41);
  std::vector<std::pair<const char*, CsrGraph>> graphs;
  graphs.emplace_back("random deg 2", random_graph(3000, 3000, 1));
  graphs.emplace_back("random deg 6", random_graph(3000, 9000, 2));
  graphs.emplace_back("geometric", geometric_graph(xyz));
  for (const auto& [name, g] : graphs) {
    for (unsigned k = 1; k <= 5; ++k) {
      const HopStableOptions opt{k, 1234, {}};
      const SubsampleResult seq = hop_stable_subsample_sequential(g, opt);
      SCOPED_TRACE(std::string(name) + " k=" + std::to_string(k));
      expect_k_hop_stable(g, seq, k);
      std::vector<SubsampleResult> par;
      for (const int threads : {1, 2, 8}) {
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
        par.push_back(hop_stable_subsample(g, opt));
      }
      for (const auto& p : par) {
        expect_same(seq, p);
        EXPECT_EQ(p.diagnostics.rounds, par[0].diagnostics.rounds);
        EXPECT_EQ(p.diagnostics.ball_searches, par[0].diagnostics.ball_searches);
      }
      EXPECT_GT(par[0].diagnostics.rounds, 0U);
    }
  }
}

TEST(HopStableSubsample, MatchesNaiveAllPairsGreedy) {
  for (unsigned seed = 0; seed < 4; ++seed) {
    const std::size_t n = 300;
    const CsrGraph g = random_graph(n, 450 + 150 * seed, 100 + seed);
    std::vector<std::vector<unsigned>> dist(n);
    for (std::size_t v = 0; v < n; ++v) dist[v] = bfs_hops(g, v, 1000);
    std::mt19937_64 rng(seed);
    std::vector<std::uint64_t> prio(n);
    for (auto& p : prio) p = rng() % 50;  // many ties: exercises the index tie-break
    std::vector<index_t> order(n);
    std::iota(order.begin(), order.end(), index_t{0});
    std::stable_sort(order.begin(), order.end(), [&](index_t a, index_t b) { return prio[a] < prio[b]; });
    for (unsigned k = 1; k <= 4; ++k) {
      std::vector<index_t> want;
      for (const index_t v : order) {
        bool free = true;
        for (const index_t s : want) free = free && dist[s][v] > k;
        if (free) want.push_back(v);
      }
      std::sort(want.begin(), want.end());
      const HopStableOptions opt{k, 0, prio};
      EXPECT_EQ(hop_stable_subsample_sequential(g, opt).sites, want) << "seed " << seed << " k " << k;
      EXPECT_EQ(hop_stable_subsample(g, opt).sites, want) << "seed " << seed << " k " << k;
    }
  }
}

TEST(HopStableSubsample, ComponentsAndIsolatedVertices) {
  // Components: a path 0-9, a triangle 10-12, a star 13-18, isolated 19, 20, 21.
  std::vector<std::pair<index_t, index_t>> edges;
  for (index_t v = 0; v < 9; ++v) edges.emplace_back(v, v + 1);
  edges.insert(edges.end(), {{10, 11}, {11, 12}, {10, 12}});
  for (index_t v = 14; v <= 18; ++v) edges.emplace_back(13, v);
  const CsrGraph g = make_undirected_csr(22, edges);
  const std::vector<std::vector<index_t>> components = {
      {0, 1, 2, 3, 4, 5, 6, 7, 8, 9}, {10, 11, 12}, {13, 14, 15, 16, 17, 18}, {19}, {20}, {21}};
  const std::vector<unsigned> diameter = {9, 1, 2, 0, 0, 0};
  for (unsigned k = 1; k <= 5; ++k) {
    const auto r = hop_stable_subsample(g, {k, 7, {}});
    expect_k_hop_stable(g, r, k);
    for (std::size_t c = 0; c < components.size(); ++c) {
      std::size_t in = 0;
      for (const index_t v : components[c]) in += r.is_site[v];
      EXPECT_GE(in, 1U);
      if (diameter[c] <= k) {  // all vertices within k hops of each other: exactly one site
        EXPECT_EQ(in, 1U) << "component " << c << " k " << k;
      }
    }
    EXPECT_EQ(r.is_site[19] + r.is_site[20] + r.is_site[21], 3);
    EXPECT_EQ(r.diagnostics.isolated_sites, 3U);
    expect_same(r, hop_stable_subsample_sequential(g, {k, 7, {}}));
  }
}

TEST(HopStableSubsample, CustomPrioritiesOnAPath) {
  for (const std::size_t n : {std::size_t{20}, std::size_t{600}}) {  // 600: more rounds than the parallel cap
    std::vector<std::pair<index_t, index_t>> edges;
    for (index_t v = 0; v + 1 < n; ++v) edges.emplace_back(v, v + 1);
    const CsrGraph g = make_undirected_csr(n, edges);
    std::vector<std::uint64_t> prio(n);
    std::iota(prio.begin(), prio.end(), std::uint64_t{0});
    for (unsigned k = 1; k <= 3; ++k) {
      std::vector<index_t> want;
      for (index_t v = 0; v < n; v += k + 1) want.push_back(v);
      EXPECT_EQ(hop_stable_subsample(g, {k, 0, prio}).sites, want);
      EXPECT_EQ(hop_stable_subsample_sequential(g, {k, 0, prio}).sites, want);
    }
    // All priorities tied: the index decides, same answer.
    const std::vector<std::uint64_t> flat(n, 5);
    std::vector<index_t> want;
    for (index_t v = 0; v < n; v += 3) want.push_back(v);
    EXPECT_EQ(hop_stable_subsample(g, {2, 0, flat}).sites, want);
  }
}

TEST(HopStableSubsample, ZeroHopsTakesEverything) {
  const CsrGraph g = random_graph(100, 300, 9);
  const auto r = hop_stable_subsample(g, {0, 0, {}});
  EXPECT_EQ(r.sites.size(), 100U);
}

TEST(HopStableSubsample, CoordinatePrioritiesMakeItShuffleInvariant) {
  const std::size_t n = 4000;
  const auto xyz = planar_points(n, 77);
  std::vector<index_t> perm(n);
  std::iota(perm.begin(), perm.end(), index_t{0});
  std::shuffle(perm.begin(), perm.end(), std::mt19937_64(5));
  std::vector<double> shuffled(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    for (int d = 0; d < 3; ++d) shuffled[3 * i + d] = xyz[3 * perm[i] + d];
  }
  auto sites_as_points = [](const std::vector<double>& pts, unsigned k) {
    const std::size_t m = pts.size() / 3;
    const CsrGraph g = geometric_graph(pts);
    const auto prio = coordinate_priorities(PointView(pts.data(), m), 99);
    const auto r = hop_stable_subsample(g, {k, 0, prio});
    std::vector<std::array<double, 3>> out;
    for (const index_t s : r.sites) out.push_back({pts[3 * s], pts[3 * s + 1], pts[3 * s + 2]});
    std::sort(out.begin(), out.end());
    return out;
  };
  for (unsigned k = 2; k <= 3; ++k) {
    const auto a = sites_as_points(xyz, k);
    EXPECT_GT(a.size(), 20U);
    EXPECT_EQ(a, sites_as_points(shuffled, k));
  }
  // The seed matters (otherwise it would not be mixed in).
  const auto p0 = coordinate_priorities(PointView(xyz.data(), n), 1);
  const auto p1 = coordinate_priorities(PointView(xyz.data(), n), 2);
  EXPECT_NE(p0, p1);
  // -0.0 and +0.0 are the same point.
  const std::vector<double> signed_zero = {0.0, 1.0, 2.0, -0.0, 1.0, 2.0};
  const auto pz = coordinate_priorities(PointView(signed_zero.data(), 2), 0);
  EXPECT_EQ(pz[0], pz[1]);
}

TEST(HopStableSubsample, SubsampleIsSpreadOnAGeometricGraph) {
  // On a uniform planar sample every site's k-ball holds a comparable number of points: the
  // largest region is not a large multiple of the mean (a striped or clumped subsample would be).
  const auto xyz = planar_points(8000, 3);
  const CsrGraph g = geometric_graph(xyz);
  const auto r = hop_stable_subsample(g, {3, 0, {}});
  expect_k_hop_stable(g, r, 3);
  const double per_site = 8000.0 / static_cast<double>(r.sites.size());
  EXPECT_GT(per_site, 5.0);
  EXPECT_LT(per_site, 400.0);
}

TEST(HopStableSubsample, RejectsWrongPrioritySize) {
  const CsrGraph g = random_graph(10, 10, 1);
  const std::vector<std::uint64_t> prio(9, 0);
  EXPECT_THROW(hop_stable_subsample(g, {2, 0, prio}), Error);
  EXPECT_THROW(hop_stable_subsample_sequential(g, {2, 0, prio}), Error);
}

TEST(HopStableSubsample, EmptyGraph) {
  const CsrGraph g = make_undirected_csr(0, {});
  EXPECT_TRUE(hop_stable_subsample(g).sites.empty());
  EXPECT_TRUE(hop_stable_subsample_sequential(g).sites.empty());
}

}  // namespace
