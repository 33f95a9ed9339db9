// Tests for step 2 (neighbourhood graph) and the CSR type: brute-force O(n^2) oracles on random
// planar and sphere samples for every rule and kNN configuration, exact-boundary behaviour on
// integer lattices, Delaunay-edge containment for c >= 2, determinism across thread counts.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <tbb/global_control.h>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/graph/csr_graph.hpp"
#include "lfsrecon/graph/neighbourhood_graph.hpp"

namespace {
using namespace lfsrecon;

std::vector<double> planar_points(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> xyz(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    const double x = u(rng), y = u(rng);
    xyz[3 * i] = x;
    xyz[3 * i + 1] = y;
    xyz[3 * i + 2] = 0.3 * x - 0.2 * y + 1.0;  // a tilted plane, so all three coordinates matter
  }
  return xyz;
}

std::vector<double> sphere_points(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<double> xyz(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    double p[3] = {g(rng), g(rng), g(rng)};
    const double len = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    for (int d = 0; d < 3; ++d) xyz[3 * i + d] = p[d] / len;
  }
  return xyz;
}

// phi = base * U(0.5, 1.5): varying, so that the max, min and mutual rules differ.
std::vector<double> varying_phi(std::size_t n, double base, unsigned seed, bool with_degenerate) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.5, 1.5);
  std::vector<double> phi(n);
  for (auto& p : phi) p = base * u(rng);
  if (with_degenerate) {
    for (std::size_t i = 7; i < n; i += 97) phi[i] = (i % 2 == 0) ? std::numeric_limits<double>::quiet_NaN()
                                                                  : std::numeric_limits<double>::infinity();
  }
  return phi;
}

double d2(const std::vector<double>& xyz, std::size_t a, std::size_t b) {
  const double dx = xyz[3 * a] - xyz[3 * b];
  const double dy = xyz[3 * a + 1] - xyz[3 * b + 1];
  const double dz = xyz[3 * a + 2] - xyz[3 * b + 2];
  return dx * dx + dy * dy + dz * dz;
}

KnnResult brute_knn(const std::vector<double>& xyz, std::size_t k) {
  const std::size_t n = xyz.size() / 3;
  KnnResult r;
  r.k = k;
  r.indices.assign(n * k, invalid_index);
  r.dist2.assign(n * k, std::numeric_limits<double>::infinity());
  std::vector<std::pair<double, index_t>> all;
  for (std::size_t i = 0; i < n; ++i) {
    all.clear();
    for (std::size_t j = 0; j < n; ++j) {
      if (j != i) all.emplace_back(d2(xyz, i, j), static_cast<index_t>(j));
    }
    const std::size_t m = std::min(k, all.size());
    std::partial_sort(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(m), all.end());
    for (std::size_t j = 0; j < m; ++j) {
      r.indices[i * k + j] = all[j].second;
      r.dist2[i * k + j] = all[j].first;
    }
  }
  return r;
}

bool in_row(const KnnResult& knn, std::size_t i, std::size_t j) {
  const auto row = knn.neighbours(i);
  return std::find(row.begin(), row.end(), static_cast<index_t>(j)) != row.end();
}

CsrGraph brute_graph(const std::vector<double>& xyz, const std::vector<double>& phi, double c, EdgeRule rule,
                     const KnnResult* knn) {
  const std::size_t n = phi.size();
  std::vector<std::pair<index_t, index_t>> edges;
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(phi[i])) continue;
    for (std::size_t j = i + 1; j < n; ++j) {
      if (!std::isfinite(phi[j])) continue;
      const double dist = d2(xyz, i, j);
      const double ri = c * phi[i], rj = c * phi[j];
      const bool a = dist <= ri * ri, b = dist <= rj * rj;
      bool keep = rule == EdgeRule::min ? (a && b) : (a || b);
      if (rule == EdgeRule::mutual) keep = keep && in_row(*knn, i, j) && in_row(*knn, j, i);
      if (keep) edges.emplace_back(static_cast<index_t>(i), static_cast<index_t>(j));
    }
  }
  return make_undirected_csr(n, edges);
}

void expect_same_graph(const CsrGraph& a, const CsrGraph& b) {
  ASSERT_EQ(a.vertex_count(), b.vertex_count());
  EXPECT_EQ(a.offsets, b.offsets);
  EXPECT_EQ(a.neighbours, b.neighbours);
}

TEST(CsrGraph, FromEdgesDropsLoopsAndDuplicates) {
  const std::vector<std::pair<index_t, index_t>> edges = {{0, 1}, {1, 0}, {2, 2}, {3, 1}, {0, 1}};
  const CsrGraph g = make_undirected_csr(5, edges);
  ASSERT_EQ(g.vertex_count(), 5U);
  EXPECT_EQ(g.edge_count(), 2U);
  EXPECT_EQ(g.degree(1), 2U);
  EXPECT_EQ(g.degree(2), 0U);
  EXPECT_EQ(g.degree(4), 0U);
  EXPECT_NO_THROW(validate_csr(g));
  EXPECT_THROW(make_undirected_csr(3, edges), Error);
}

TEST(CsrGraph, ValidateFindsAsymmetryAndDisorder) {
  CsrGraph g;
  g.offsets = {0, 1, 1};
  g.neighbours = {1};  // 0 -> 1 without 1 -> 0
  EXPECT_THROW(validate_csr(g), Error);
  g.offsets = {0, 2, 3, 4};
  g.neighbours = {2, 1, 0, 0};  // row 0 not ascending
  EXPECT_THROW(validate_csr(g), Error);
  g.neighbours = {1, 2, 0, 0};
  EXPECT_NO_THROW(validate_csr(g));
}

struct BruteCase {
  bool sphere;
  EdgeRule rule;
  std::size_t k;  // 0: no kNN input
};

class NeighbourhoodGraphBrute : public ::testing::TestWithParam<BruteCase> {};

TEST_P(NeighbourhoodGraphBrute, EqualsBruteForce) {
  const BruteCase bc = GetParam();
  const std::size_t n = 2000;
  const auto xyz = bc.sphere ? sphere_points(n, 11) : planar_points(n, 12);
  // Mean spacing: sqrt(area / n); phi around half of it, as a Voronoi-cell radius would be.
  const double spacing = std::sqrt((bc.sphere ? 4.0 * M_PI : 1.0) / static_cast<double>(n));
  const auto phi = varying_phi(n, 0.6 * spacing, 13, true);
  KnnResult knn;
  if (bc.k > 0) knn = brute_knn(xyz, bc.k);
  const double c = 2.5;
  const NeighbourhoodGraph got =
      neighbourhood_graph(PointView(xyz.data(), n), phi, bc.k > 0 ? &knn : nullptr, {c, bc.rule});
  const CsrGraph want = brute_graph(xyz, phi, c, bc.rule, bc.k > 0 ? &knn : nullptr);
  expect_same_graph(got.graph, want);
  EXPECT_NO_THROW(validate_csr(got.graph));
  const auto& dg = got.diagnostics;
  EXPECT_EQ(dg.edges, want.edge_count());
  EXPECT_GT(dg.edges, n);  // not vacuous
  std::size_t degenerate = 0, isolated = 0, maxdeg = 0;
  for (std::size_t i = 0; i < n; ++i) {
    degenerate += std::isfinite(phi[i]) ? 0 : 1;
    isolated += want.degree(i) == 0 ? 1 : 0;
    maxdeg = std::max(maxdeg, want.degree(i));
    if (!std::isfinite(phi[i])) {
      EXPECT_EQ(got.graph.degree(i), 0U);
    }
  }
  EXPECT_EQ(dg.degenerate, degenerate);
  EXPECT_EQ(dg.isolated, isolated);
  EXPECT_EQ(dg.max_degree, maxdeg);
  EXPECT_EQ(dg.queries_from_knn + dg.queries_from_tree, n - degenerate);
  if (bc.k == 0) {
    EXPECT_EQ(dg.queries_from_knn, 0U);
  }
  if (bc.k == 8) {  // short rows: both paths must be exercised for the test to mean something
    EXPECT_GT(dg.queries_from_knn, 0U);
    EXPECT_GT(dg.queries_from_tree, 0U);
  }
}

INSTANTIATE_TEST_SUITE_P(Rules, NeighbourhoodGraphBrute,
                         ::testing::Values(BruteCase{false, EdgeRule::max, 0}, BruteCase{false, EdgeRule::max, 8},
                                           BruteCase{false, EdgeRule::max, 24}, BruteCase{false, EdgeRule::min, 0},
                                           BruteCase{false, EdgeRule::min, 8}, BruteCase{false, EdgeRule::mutual, 8},
                                           BruteCase{false, EdgeRule::mutual, 24}, BruteCase{true, EdgeRule::max, 0},
                                           BruteCase{true, EdgeRule::max, 8}, BruteCase{true, EdgeRule::max, 24},
                                           BruteCase{true, EdgeRule::min, 8}, BruteCase{true, EdgeRule::min, 24},
                                           BruteCase{true, EdgeRule::mutual, 8}, BruteCase{true, EdgeRule::mutual, 24}));

// A few samples with a large phi (a sparse outlier region) are the only balls the kNN rows cannot
// answer: they take the linear-scan path, and their long edges come back through the transpose.
TEST(NeighbourhoodGraph, FewLargeBallsAgreeWithBruteForce) {
  const std::size_t n = 2000;
  const auto xyz = planar_points(n, 51);
  auto phi = varying_phi(n, 0.5 / std::sqrt(static_cast<double>(n)), 52, false);
  for (const std::size_t i : {3, 400, 401, 1200, 1999}) phi[i] *= 6.0;
  const KnnResult knn = brute_knn(xyz, 16);
  for (const EdgeRule rule : {EdgeRule::max, EdgeRule::min, EdgeRule::mutual}) {
    const auto got = neighbourhood_graph(PointView(xyz.data(), n), phi, &knn, {2.5, rule});
    EXPECT_GE(got.diagnostics.queries_from_tree, 1U);
    EXPECT_LE(got.diagnostics.queries_from_tree, 16U);
    expect_same_graph(got.graph, brute_graph(xyz, phi, 2.5, rule, &knn));
  }
  EXPECT_GT(neighbourhood_graph(PointView(xyz.data(), n), phi, &knn).graph.degree(400), 30U);
}

// Above kGridMin points the rows are processed in Morton order and the balls the rows cannot hold
// are answered by the Morton grid: short rows (k = 8) make both paths and the one-sided pairs
// (extras) frequent. Checked for every rule, without rows, and for 1, 2 and 8 threads.
TEST(NeighbourhoodGraph, GridPathEqualsBruteForce) {
  const std::size_t n = 5000;
  const auto xyz = sphere_points(n, 61);
  const auto phi = varying_phi(n, 0.6 * std::sqrt(4.0 * M_PI / static_cast<double>(n)), 62, true);
  const KnnResult knn = brute_knn(xyz, 8);
  const PointView pv(xyz.data(), n);
  for (const EdgeRule rule : {EdgeRule::max, EdgeRule::min, EdgeRule::mutual}) {
    const CsrGraph want = brute_graph(xyz, phi, 2.5, rule, &knn);
    for (const int threads : {1, 2, 8}) {
      tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
      const auto got = neighbourhood_graph(pv, phi, &knn, {2.5, rule});
      expect_same_graph(got.graph, want);
      EXPECT_GT(got.diagnostics.queries_from_tree, 16U);  // the grid, not the scan, answered them
      EXPECT_GT(got.diagnostics.queries_from_knn, 16U);
    }
  }
  const auto tree_only = neighbourhood_graph(pv, phi, nullptr, {2.5, EdgeRule::max});
  expect_same_graph(tree_only.graph, brute_graph(xyz, phi, 2.5, EdgeRule::max, nullptr));
}

// Coordinates far from the origin relative to the radii (as in projected survey data): the grid's
// cell ranges must still hold every point of a ball despite the rounding of x -/+ r.
TEST(NeighbourhoodGraph, FarFromOriginEqualsBruteForce) {
  const std::size_t n = 5000;
  auto xyz = planar_points(n, 91);
  for (std::size_t i = 0; i < xyz.size(); ++i) xyz[i] = xyz[i] + (i % 3 == 2 ? -3.0e5 : 2.5e5);
  const auto phi = varying_phi(n, 0.6 / std::sqrt(static_cast<double>(n)), 92, false);
  const KnnResult knn = brute_knn(xyz, 8);
  const PointView pv(xyz.data(), n);
  const auto got = neighbourhood_graph(pv, phi, &knn, {2.5, EdgeRule::max});
  EXPECT_GT(got.diagnostics.queries_from_tree, 16U);
  expect_same_graph(got.graph, brute_graph(xyz, phi, 2.5, EdgeRule::max, &knn));
  expect_same_graph(neighbourhood_graph(pv, phi, nullptr, {2.5, EdgeRule::max}).graph, got.graph);
}

// Extreme scales: at 2^±660 the squared radii overflow to inf (every kNN pair and every ball an
// edge: inf <= inf, the complete graph) or underflow to 0. The graph is built on an exactly scaled
// copy, so it is the unscaled graph, edge for edge.
TEST(NeighbourhoodGraph, ExtremeScalesGiveTheUnscaledGraph) {
  const std::size_t n = 3000;
  const auto xyz = sphere_points(n, 81);
  const auto phi = varying_phi(n, 0.6 / std::sqrt(static_cast<double>(n)), 82, false);
  const KnnResult knn = brute_knn(xyz, 8);
  const auto ref = neighbourhood_graph(PointView(xyz.data(), n), phi, &knn, {2.5, EdgeRule::max});
  for (const double s : {0x1p660, 0x1p-660}) {
    std::vector<double> sx = xyz, sphi = phi;
    for (double& c : sx) c *= s;
    for (double& v : sphi) v *= s;
    KnnResult sk = knn;
    for (double& d : sk.dist2) d *= s * s;  // inf or 0, as a kNN at this scale would give
    const auto got = neighbourhood_graph(PointView(sx.data(), n), sphi, &sk, {2.5, EdgeRule::max});
    expect_same_graph(got.graph, ref.graph);
    expect_same_graph(neighbourhood_graph(PointView(sx.data(), n), sphi, nullptr, {2.5, EdgeRule::max}).graph, ref.graph);
  }
}

// The graph relies on the kNN distances only as a shortcut ("closer than the last entry, hence in
// the row") and checks them against the points: wrong distances must not change the graph.
TEST(NeighbourhoodGraph, WrongKnnDistancesDoNotChangeTheGraph) {
  const std::size_t n = 5000;
  const auto xyz = planar_points(n, 71);
  const auto phi = varying_phi(n, 0.6 / std::sqrt(static_cast<double>(n)), 72, false);
  KnnResult knn = brute_knn(xyz, 10);
  for (double& d : knn.dist2) d *= 4.0;  // every "reach" too far: a trusted shortcut would drop extras
  const auto got = neighbourhood_graph(PointView(xyz.data(), n), phi, &knn, {2.5, EdgeRule::max});
  expect_same_graph(got.graph, brute_graph(xyz, phi, 2.5, EdgeRule::max, &knn));
}

TEST(NeighbourhoodGraph, RejectsKnnRowRepeatingAPoint) {
  const auto xyz = planar_points(50, 81);
  KnnResult knn = brute_knn(xyz, 4);
  knn.indices[3 * 4 + 1] = knn.indices[3 * 4 + 0];
  const std::vector<double> phi(50, 10.0);  // every candidate accepted
  try {
    neighbourhood_graph(PointView(xyz.data(), 50), phi, &knn);
    ADD_FAILURE() << "no exception";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::invalid_argument);
    EXPECT_NE(std::string(e.what()).find("row 3"), std::string::npos) << e.what();
  }
}

TEST(NeighbourhoodGraph, RulesAreNestedAndDiffer) {
  const std::size_t n = 1500;
  const auto xyz = sphere_points(n, 5);
  const auto phi = varying_phi(n, 0.6 * std::sqrt(4.0 * M_PI / static_cast<double>(n)), 6, false);
  const KnnResult knn = brute_knn(xyz, 12);
  const PointView pv(xyz.data(), n);
  const auto gmax = neighbourhood_graph(pv, phi, &knn, {2.5, EdgeRule::max}).graph;
  const auto gmin = neighbourhood_graph(pv, phi, &knn, {2.5, EdgeRule::min}).graph;
  const auto gmut = neighbourhood_graph(pv, phi, &knn, {2.5, EdgeRule::mutual}).graph;
  EXPECT_LT(gmin.edge_count(), gmax.edge_count());
  EXPECT_LT(gmut.edge_count(), gmax.edge_count());
  for (std::size_t v = 0; v < n; ++v) {
    const auto big = gmax.neighbours_of(v);
    for (const auto* sub : {&gmin, &gmut}) {
      const auto row = sub->neighbours_of(v);
      EXPECT_TRUE(std::includes(big.begin(), big.end(), row.begin(), row.end())) << "vertex " << v;
    }
  }
}

// Integer lattice: the axis neighbours sit exactly at c*phi = 1, the diagonals at sqrt(2).
TEST(NeighbourhoodGraph, DistanceExactlyAtRadiusIsAnEdge) {
  const std::size_t side = 20, n = side * side;
  std::vector<double> xyz;
  for (std::size_t i = 0; i < side; ++i) {
    for (std::size_t j = 0; j < side; ++j) xyz.insert(xyz.end(), {double(i), double(j), 0.0});
  }
  const std::vector<double> phi(n, 0.5);
  const PointView pv(xyz.data(), n);
  const auto tree_only = neighbourhood_graph(pv, phi, nullptr, {2.0, EdgeRule::max});
  const KnnResult knn4 = brute_knn(xyz, 4);  // 4th neighbour at exactly the radius: must go to the tree
  const KnnResult knn8 = brute_knn(xyz, 8);  // 8th neighbour beyond the radius: served from the row
  const auto with4 = neighbourhood_graph(pv, phi, &knn4, {2.0, EdgeRule::max});
  const auto with8 = neighbourhood_graph(pv, phi, &knn8, {2.0, EdgeRule::max});
  // 2nd neighbour at the radius with more points tied behind it: the row must not be trusted.
  const KnnResult knn2 = brute_knn(xyz, 2);
  const auto with2 = neighbourhood_graph(pv, phi, &knn2, {2.0, EdgeRule::max});
  expect_same_graph(tree_only.graph, with2.graph);
  expect_same_graph(tree_only.graph, with4.graph);
  expect_same_graph(tree_only.graph, with8.graph);
  EXPECT_EQ(with8.diagnostics.queries_from_knn, n);
  EXPECT_GT(with4.diagnostics.queries_from_tree, n / 2);
  for (std::size_t i = 0; i < side; ++i) {
    for (std::size_t j = 0; j < side; ++j) {
      const std::size_t expect = 4 - (i == 0 || i == side - 1 ? 1 : 0) - (j == 0 || j == side - 1 ? 1 : 0);
      EXPECT_EQ(tree_only.graph.degree(i * side + j), expect) << i << "," << j;
    }
  }
  EXPECT_EQ(tree_only.diagnostics.edges, 2 * side * (side - 1));
}

TEST(NeighbourhoodGraph, DuplicatesWithZeroPhiAreConnected) {
  const std::vector<double> xyz = {0, 0, 0, 0, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0};
  const std::vector<double> phi(5, 0.0);
  const auto g = neighbourhood_graph(PointView(xyz.data(), 5), phi, nullptr).graph;
  EXPECT_EQ(g.edge_count(), 1U + 3U);
  EXPECT_EQ(g.degree(0), 1U);
  EXPECT_EQ(g.degree(2), 2U);
}

// Hexagonal lattice (spacing 1) in a tilted plane: the Voronoi cell is a hexagon of circumradius
// 1/sqrt(3) and the Delaunay edges are the 6 nearest neighbours; for 2 <= c <= 2.9 the ball
// c/sqrt(3) < sqrt(3) reaches exactly those.
TEST(NeighbourhoodGraph, HexLatticeDelaunayEdges) {
  const int side = 30;
  std::vector<double> xyz;
  const double e1[3] = {1.0 / std::sqrt(2.0), 0.0, 1.0 / std::sqrt(2.0)};
  const double e2[3] = {0.0, 1.0, 0.0};
  for (int i = 0; i < side; ++i) {
    for (int j = 0; j < side; ++j) {
      const double u = i + 0.5 * j, v = j * std::sqrt(3.0) / 2.0;
      for (int d = 0; d < 3; ++d) xyz.push_back(u * e1[d] + v * e2[d] + 5.0);
    }
  }
  const std::size_t n = xyz.size() / 3;
  const std::vector<double> phi(n, 1.0 / std::sqrt(3.0));
  for (const double c : {2.0, 2.5}) {
    const auto g = neighbourhood_graph(PointView(xyz.data(), n), phi, nullptr, {c, EdgeRule::max}).graph;
    for (int i = 1; i + 1 < side; ++i) {
      for (int j = 1; j + 1 < side; ++j) {
        const std::size_t v = static_cast<std::size_t>(i * side + j);
        ASSERT_EQ(g.degree(v), 6U) << "c=" << c << " vertex " << i << "," << j;
        for (const index_t u : g.neighbours_of(v)) EXPECT_NEAR(std::sqrt(d2(xyz, v, u)), 1.0, 1e-9);
      }
    }
  }
}

// Generic planar points: brute-force Delaunay triangulation (empty circumcircles), phi(s) = the
// largest circumradius of a Delaunay triangle at s. Every Delaunay edge st is a chord of such a
// circle, so |st| <= 2 phi(s): the graph with c >= 2 contains the whole Delaunay graph.
TEST(NeighbourhoodGraph, ContainsDelaunayEdgesOfJitteredLattice) {
  const int side = 11;
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> jit(-0.3, 0.3);
  std::vector<double> xy;
  for (int i = 0; i < side; ++i) {
    for (int j = 0; j < side; ++j) xy.insert(xy.end(), {i + jit(rng), j + jit(rng)});
  }
  const std::size_t n = xy.size() / 2;
  std::vector<double> phi(n, 0.0);
  std::vector<std::pair<index_t, index_t>> delaunay;
  for (std::size_t a = 0; a < n; ++a) {
    for (std::size_t b = a + 1; b < n; ++b) {
      for (std::size_t c = b + 1; c < n; ++c) {
        const double ax = xy[2 * a], ay = xy[2 * a + 1], bx = xy[2 * b] - ax, by = xy[2 * b + 1] - ay;
        const double cx = xy[2 * c] - ax, cy = xy[2 * c + 1] - ay;
        const double det = 2.0 * (bx * cy - by * cx);
        if (std::abs(det) < 1e-9) continue;
        const double b2 = bx * bx + by * by, c2 = cx * cx + cy * cy;
        const double ux = (cy * b2 - by * c2) / det, uy = (bx * c2 - cx * b2) / det;
        const double r2 = ux * ux + uy * uy;
        if (r2 > 9.0) continue;  // a Delaunay circle of this lattice is far smaller; skip hull slivers early
        bool empty = true;
        for (std::size_t q = 0; q < n && empty; ++q) {
          if (q == a || q == b || q == c) continue;
          const double qx = xy[2 * q] - ax - ux, qy = xy[2 * q + 1] - ay - uy;
          empty = qx * qx + qy * qy > r2 * (1.0 + 1e-12);
        }
        if (!empty) continue;
        const double r = std::sqrt(r2);
        for (const std::size_t s : {a, b, c}) phi[s] = std::max(phi[s], r);
        delaunay.emplace_back(index_t(a), index_t(b));
        delaunay.emplace_back(index_t(b), index_t(c));
        delaunay.emplace_back(index_t(a), index_t(c));
      }
    }
  }
  const CsrGraph dt = make_undirected_csr(n, delaunay);
  ASSERT_GT(dt.edge_count(), 2 * n);  // a triangulation of a grid has ~3n edges
  std::vector<double> xyz;
  for (std::size_t i = 0; i < n; ++i) xyz.insert(xyz.end(), {xy[2 * i], xy[2 * i + 1], 0.0});
  // 2 * (1 + 1e-9): the circumradius above is itself rounded.
  for (const double c : {2.0 * (1.0 + 1e-9), 2.5}) {
    const auto g = neighbourhood_graph(PointView(xyz.data(), n), phi, nullptr, {c, EdgeRule::max}).graph;
    for (std::size_t v = 0; v < n; ++v) {
      const auto want = dt.neighbours_of(v);
      const auto have = g.neighbours_of(v);
      EXPECT_TRUE(std::includes(have.begin(), have.end(), want.begin(), want.end())) << "vertex " << v << " c=" << c;
    }
  }
}

TEST(NeighbourhoodGraph, DeterministicAcrossThreadCounts) {
  const std::size_t n = 20000;
  const auto xyz = sphere_points(n, 21);
  const auto phi = varying_phi(n, 0.6 * std::sqrt(4.0 * M_PI / static_cast<double>(n)), 22, true);
  const std::size_t nk = 4000;  // brute-force kNN stays cheap
  const auto xyz_k = planar_points(nk, 23);
  const auto phi_k = varying_phi(nk, 0.6 / std::sqrt(double(nk)), 24, true);
  const KnnResult knn = brute_knn(xyz_k, 10);
  std::vector<NeighbourhoodGraph> tree_runs, knn_runs;
  for (const int threads : {1, 2, 8}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
    tree_runs.push_back(neighbourhood_graph(PointView(xyz.data(), n), phi, nullptr, {2.5, EdgeRule::max}));
    knn_runs.push_back(neighbourhood_graph(PointView(xyz_k.data(), nk), phi_k, &knn, {2.5, EdgeRule::mutual}));
  }
  for (std::size_t r = 1; r < tree_runs.size(); ++r) {
    expect_same_graph(tree_runs[0].graph, tree_runs[r].graph);
    expect_same_graph(knn_runs[0].graph, knn_runs[r].graph);
    EXPECT_EQ(tree_runs[0].diagnostics.max_degree, tree_runs[r].diagnostics.max_degree);
    EXPECT_EQ(knn_runs[0].diagnostics.queries_from_knn, knn_runs[r].diagnostics.queries_from_knn);
  }
  EXPECT_GT(tree_runs[0].diagnostics.edges, n);
}

TEST(NeighbourhoodGraph, FloatInputMatchesWidenedDoubles) {
  const std::size_t n = 3000;
  const auto xyz = planar_points(n, 31);
  std::vector<float> xyz_f(xyz.begin(), xyz.end());
  std::vector<double> widened(xyz_f.begin(), xyz_f.end());
  const auto phi = varying_phi(n, 0.6 / std::sqrt(double(n)), 32, false);
  const auto gf = neighbourhood_graph(PointView(xyz_f.data(), n), phi, nullptr).graph;
  const auto gd = neighbourhood_graph(PointView(widened.data(), n), phi, nullptr).graph;
  expect_same_graph(gf, gd);
}

TEST(NeighbourhoodGraph, RejectsBadInput) {
  auto xyz = planar_points(10, 1);
  std::vector<double> phi(10, 0.1);
  const PointView pv(xyz.data(), 10);
  auto expect_invalid = [](auto&& f) {
    try {
      f();
      ADD_FAILURE() << "no exception";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::invalid_argument) << e.what();
    }
  };
  expect_invalid([&] { neighbourhood_graph(pv, std::span<const double>(phi.data(), 9), nullptr); });
  expect_invalid([&] { neighbourhood_graph(pv, phi, nullptr, {0.0, EdgeRule::max}); });
  expect_invalid([&] { neighbourhood_graph(pv, phi, nullptr, {std::nan(""), EdgeRule::max}); });
  expect_invalid([&] { neighbourhood_graph(pv, phi, nullptr, {2.5, EdgeRule::mutual}); });
  const KnnResult small = brute_knn(planar_points(5, 2), 3);
  expect_invalid([&] { neighbourhood_graph(pv, phi, &small, {}); });
  phi[3] = -1.0;
  expect_invalid([&] { neighbourhood_graph(pv, phi, nullptr); });
  phi[3] = 0.1;
  xyz[4] = std::numeric_limits<double>::infinity();
  expect_invalid([&] { neighbourhood_graph(PointView(xyz.data(), 10), phi, nullptr); });
}

TEST(NeighbourhoodGraph, EmptyAndSingle) {
  const auto g0 = neighbourhood_graph(PointView(), {}, nullptr).graph;
  EXPECT_EQ(g0.vertex_count(), 0U);
  const std::vector<double> one = {1, 2, 3};
  const std::vector<double> phi = {1.0};
  const auto r1 = neighbourhood_graph(PointView(one.data(), 1), phi, nullptr);
  EXPECT_EQ(r1.graph.vertex_count(), 1U);
  EXPECT_EQ(r1.diagnostics.isolated, 1U);
}

}  // namespace
