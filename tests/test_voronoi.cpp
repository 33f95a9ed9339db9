// Tests for step 4 (graph Voronoi diagram): parallel == sequential for 1/2/8 threads, hop equal to
// an independent multi-source BFS, the documented parent tie rule checked vertex by vertex,
// connected regions with hop radius <= k for k-hop-stable sites, unreachable components, the tie
// rule on hand-made cases, and bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <tbb/global_control.h>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/graph/csr_graph.hpp"
#include "lfsrecon/graph/neighbourhood_graph.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"
#include "lfsrecon/voronoi/graph_voronoi.hpp"

namespace {
using namespace lfsrecon;

std::vector<double> sample(std::size_t n, unsigned seed, bool sphere) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> xyz(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    if (sphere) {
      double p[3] = {g(rng), g(rng), g(rng)};
      const double len = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
      for (int d = 0; d < 3; ++d) xyz[3 * i + d] = p[d] / len;
    } else {
      xyz[3 * i] = u(rng);
      xyz[3 * i + 1] = u(rng);
      xyz[3 * i + 2] = 0.1 * xyz[3 * i + 1];
    }
  }
  return xyz;
}

CsrGraph geometric_graph(const std::vector<double>& xyz, bool sphere) {
  const std::size_t n = xyz.size() / 3;
  const double area = sphere ? 4.0 * M_PI : 1.0;
  const std::vector<double> phi(n, 0.6 * std::sqrt(area / static_cast<double>(n)));
  return neighbourhood_graph(PointView(xyz.data(), n), phi, nullptr).graph;
}

double d2(const std::vector<double>& xyz, std::size_t a, std::size_t b) {
  const double dx = xyz[3 * a] - xyz[3 * b];
  const double dy = xyz[3 * a + 1] - xyz[3 * b + 1];
  const double dz = xyz[3 * a + 2] - xyz[3 * b + 2];
  return dx * dx + dy * dy + dz * dz;
}

std::vector<std::uint32_t> bfs_from(const CsrGraph& g, std::span<const index_t> sources, std::span<const unsigned char> allowed = {}) {
  std::vector<std::uint32_t> hop(g.vertex_count(), invalid_hop);
  std::vector<index_t> queue;
  for (const index_t s : sources) {
    hop[s] = 0;
    queue.push_back(s);
  }
  for (std::size_t h = 0; h < queue.size(); ++h) {
    for (const index_t u : g.neighbours_of(queue[h])) {
      if (hop[u] != invalid_hop || (!allowed.empty() && allowed[u] == 0)) continue;
      hop[u] = hop[queue[h]] + 1;
      queue.push_back(u);
    }
  }
  return hop;
}

void expect_same(const GraphVoronoi& a, const GraphVoronoi& b) {
  EXPECT_EQ(a.owner, b.owner);
  EXPECT_EQ(a.hop, b.hop);
  EXPECT_EQ(a.diagnostics.max_hop, b.diagnostics.max_hop);
  EXPECT_EQ(a.diagnostics.max_region_size, b.diagnostics.max_region_size);
  EXPECT_EQ(a.diagnostics.unreachable, b.diagnostics.unreachable);
}

// Checks hop against an independent BFS, the parent tie rule, connectivity and the hop radius.
void expect_valid_diagram(const CsrGraph& g, std::span<const index_t> sites, const std::vector<double>& xyz,
                          std::span<const std::uint64_t> prio, const GraphVoronoi& vd, unsigned max_radius) {
  const std::size_t n = g.vertex_count();
  const auto hop = bfs_from(g, sites);
  EXPECT_EQ(vd.hop, hop);
  for (std::size_t v = 0; v < n; ++v) {
    if (hop[v] == invalid_hop) {
      EXPECT_EQ(vd.owner[v], invalid_index);
      continue;
    }
    ASSERT_NE(vd.owner[v], invalid_index);
    ASSERT_LE(vd.hop[v], max_radius) << "vertex " << v;
    if (hop[v] == 0) {
      EXPECT_EQ(vd.owner[v], v);
      continue;
    }
    // The owner must be offered by some parent, and no parent offers a better one.
    bool offered = false;
    const index_t o = vd.owner[v];
    for (const index_t u : g.neighbours_of(v)) {
      if (hop[u] + 1 != hop[v]) continue;
      const index_t s = vd.owner[u];
      offered = offered || s == o;
      const double ds = xyz.empty() ? 0.0 : d2(xyz, s, v), dov = xyz.empty() ? 0.0 : d2(xyz, o, v);
      const std::uint64_t ps = prio.empty() ? 0 : prio[s], po = prio.empty() ? 0 : prio[o];
      const bool better = ds < dov || (ds == dov && (ps < po || (ps == po && s < o)));
      EXPECT_FALSE(better) << "vertex " << v << ": parent offers site " << s << " over " << o;
    }
    EXPECT_TRUE(offered) << "vertex " << v;
  }
  // Each region is connected: a BFS from the site inside the region reaches all its members, and
  // its in-region hop count equals the global one (shortest paths stay inside the region).
  std::vector<unsigned char> member(n, 0);
  for (const index_t s : sites) {
    std::vector<index_t> members;
    for (std::size_t v = 0; v < n; ++v) {
      member[v] = vd.owner[v] == s ? 1 : 0;
      if (member[v] != 0) members.push_back(static_cast<index_t>(v));
    }
    const index_t src[1] = {s};
    const auto inner = bfs_from(g, src, member);
    for (const index_t v : members) ASSERT_EQ(inner[v], vd.hop[v]) << "site " << s << " member " << v;
  }
}

TEST(GraphVoronoi, ParallelEqualsSequentialAndIsValid) {
  for (const bool sphere : {false, true}) {
    const std::size_t n = 4000;
    const auto xyz = sample(n, sphere ? 3 : 4, sphere);
    const CsrGraph g = geometric_graph(xyz, sphere);
    const auto prio = coordinate_priorities(PointView(xyz.data(), n), 5);
    for (unsigned k = 1; k <= 4; ++k) {
      const auto sub = hop_stable_subsample(g, {k, 0, prio});
      for (const bool euclid : {true, false}) {
        for (const bool with_prio : {true, false}) {
          SCOPED_TRACE("sphere " + std::to_string(sphere) + " k " + std::to_string(k) + " euclid " +
                       std::to_string(euclid) + " prio " + std::to_string(with_prio));
          const PointView pv = euclid ? PointView(xyz.data(), n) : PointView();
          const GraphVoronoiOptions opt{with_prio ? std::span<const std::uint64_t>(prio) : std::span<const std::uint64_t>()};
          const GraphVoronoi ref = graph_voronoi_sequential(g, sub.sites, pv, opt);
          expect_valid_diagram(g, sub.sites, euclid ? xyz : std::vector<double>{}, opt.priorities, ref, k);
          EXPECT_EQ(ref.diagnostics.sites, sub.sites.size());
          EXPECT_EQ(ref.diagnostics.unreachable, 0U);
          EXPECT_LE(ref.diagnostics.max_hop, k);
          for (const int threads : {1, 2, 8}) {
            tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
            expect_same(ref, graph_voronoi(g, sub.sites, pv, opt));
          }
        }
      }
    }
  }
}

TEST(GraphVoronoi, ArbitrarySitesAndUnreachableComponents) {
  // Two geometric components (x shifted apart) plus isolated vertices; sites only in the first.
  const std::size_t half = 1500;
  auto xyz = sample(half, 8, false);
  auto other = sample(half, 9, false);
  for (std::size_t i = 0; i < half; ++i) other[3 * i] += 10.0;
  xyz.insert(xyz.end(), other.begin(), other.end());
  xyz.insert(xyz.end(), {50.0, 50.0, 50.0, -50.0, 0.0, 0.0});
  const std::size_t n = xyz.size() / 3;
  const CsrGraph g = geometric_graph(xyz, false);
  std::vector<index_t> sites;
  for (index_t v = 0; v < half; v += 97) sites.push_back(v);
  sites.push_back(sites.front());  // duplicate: merged
  const GraphVoronoi ref = graph_voronoi_sequential(g, sites, PointView(xyz.data(), n));
  const auto reach = bfs_from(g, sites);
  const std::size_t unreachable = static_cast<std::size_t>(std::count(reach.begin(), reach.end(), invalid_hop));
  EXPECT_GE(unreachable, half + 2);
  EXPECT_EQ(ref.diagnostics.unreachable, unreachable);
  EXPECT_EQ(ref.diagnostics.sites, sites.size() - 1);
  EXPECT_EQ(ref.owner[n - 1], invalid_index);
  EXPECT_EQ(ref.hop[n - 1], invalid_hop);
  std::vector<index_t> unique_sites(sites.begin(), sites.end() - 1);
  expect_valid_diagram(g, unique_sites, xyz, {}, ref, 1000);
  for (const int threads : {1, 2, 8}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
    expect_same(ref, graph_voronoi(g, sites, PointView(xyz.data(), n)));
  }
}

TEST(GraphVoronoi, TieRule) {
  // Path a=0 - v=1 - b=2; v is one hop from both sites.
  const std::vector<std::pair<index_t, index_t>> edges = {{0, 1}, {1, 2}};
  const CsrGraph g = make_undirected_csr(3, edges);
  const std::vector<index_t> sites = {0, 2};
  const std::vector<double> near_a = {0, 0, 0, 1, 0, 0, 3, 0, 0};
  const std::vector<double> near_b = {0, 0, 0, 2, 0, 0, 3, 0, 0};
  const std::vector<double> equal = {0, 0, 0, 1, 0, 0, 2, 0, 0};
  EXPECT_EQ(graph_voronoi(g, sites, PointView(near_a.data(), 3)).owner[1], 0U);
  EXPECT_EQ(graph_voronoi(g, sites, PointView(near_b.data(), 3)).owner[1], 2U);
  EXPECT_EQ(graph_voronoi(g, sites, PointView(equal.data(), 3)).owner[1], 0U);  // index
  const std::vector<std::uint64_t> prio = {9, 0, 3};
  EXPECT_EQ(graph_voronoi(g, sites, PointView(equal.data(), 3), {prio}).owner[1], 2U);  // priority
  EXPECT_EQ(graph_voronoi(g, sites, PointView(near_a.data(), 3), {prio}).owner[1], 0U);  // distance first
  EXPECT_EQ(graph_voronoi(g, sites, PointView(), {prio}).owner[1], 2U);
  EXPECT_EQ(graph_voronoi_sequential(g, sites, PointView(near_b.data(), 3)).owner[1], 2U);
}

TEST(GraphVoronoi, FloatPointsMatchWidenedDoubles) {
  const std::size_t n = 3000;
  const auto xyz = sample(n, 12, true);
  const std::vector<float> xyz_f(xyz.begin(), xyz.end());
  const std::vector<double> widened(xyz_f.begin(), xyz_f.end());
  const CsrGraph g = geometric_graph(widened, true);
  const auto sites = hop_stable_subsample(g, {2, 0, {}}).sites;
  const auto a = graph_voronoi(g, sites, PointView(xyz_f.data(), n));
  const auto b = graph_voronoi_sequential(g, sites, PointView(widened.data(), n));
  expect_same(a, b);
  expect_valid_diagram(g, sites, widened, {}, a, 2);
}

TEST(GraphVoronoi, NoSites) {
  const CsrGraph g = make_undirected_csr(4, std::vector<std::pair<index_t, index_t>>{{0, 1}, {2, 3}});
  const auto vd = graph_voronoi(g, {}, PointView());
  EXPECT_EQ(vd.diagnostics.unreachable, 4U);
  EXPECT_EQ(vd.owner, std::vector<index_t>(4, invalid_index));
}

TEST(GraphVoronoi, RejectsBadInput) {
  const CsrGraph g = make_undirected_csr(3, std::vector<std::pair<index_t, index_t>>{{0, 1}});
  const std::vector<index_t> bad_site = {3};
  EXPECT_THROW(graph_voronoi(g, bad_site, PointView()), Error);
  EXPECT_THROW(graph_voronoi_sequential(g, bad_site, PointView()), Error);
  const std::vector<index_t> sites = {0};
  const std::vector<double> two = {0, 0, 0, 1, 1, 1};
  EXPECT_THROW(graph_voronoi(g, sites, PointView(two.data(), 2)), Error);
  const std::vector<std::uint64_t> prio(2, 0);
  EXPECT_THROW(graph_voronoi(g, sites, PointView(), {prio}), Error);
}

}  // namespace
