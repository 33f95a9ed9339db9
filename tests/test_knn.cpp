// Tests for the kNN stage: knn_wspd and knn_kdtree (input order and Morton order) must equal an
// independent brute-force oracle bit for bit on random, surface, lattice (many equal distances),
// duplicate-heavy and tiny clouds, for float, double and strided views, and for any thread count.
// Also checks the fair split tree invariants that the WSPD argument relies on.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <numbers>
#include <random>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include <tbb/global_control.h>
#include <tbb/task_arena.h>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/knn/fair_split_tree.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/knn/knn_kdtree.hpp"
#include "lfsrecon/knn/knn_wspd.hpp"

namespace {

using lfsrecon::index_t;
using lfsrecon::invalid_index;
using lfsrecon::KnnResult;
using lfsrecon::PointView;
using Cloud = std::vector<double>;  // xyz interleaved

// ---- oracle -------------------------------------------------------------------------------

struct Row {
  std::vector<index_t> idx;
  std::vector<double> d2;
};

double coord(const PointView& v, std::size_t i, int d) { return v.coord(i, d); }

// Independent of the library: full sort of all (dist2, j) for one query.
Row oracle_row(const PointView& v, std::size_t i, std::size_t k) {
  std::vector<std::pair<double, index_t>> all;
  all.reserve(v.size());
  const double px = coord(v, i, 0), py = coord(v, i, 1), pz = coord(v, i, 2);
  for (std::size_t j = 0; j < v.size(); ++j) {
    if (j == i) continue;
    const double dx = px - coord(v, j, 0);
    const double dy = py - coord(v, j, 1);
    const double dz = pz - coord(v, j, 2);
    all.emplace_back(dx * dx + dy * dy + dz * dz, static_cast<index_t>(j));
  }
  const std::size_t take = std::min(k, all.size());
  std::partial_sort(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(take), all.end());
  Row r;
  r.idx.assign(k, invalid_index);
  r.d2.assign(k, std::numeric_limits<double>::infinity());
  for (std::size_t t = 0; t < take; ++t) r.idx[t] = all[t].second, r.d2[t] = all[t].first;
  return r;
}

// Oracle rows for every `step`-th query (all rows when rows >= n, else an evenly spread subset),
// computed once per cloud and compared with every method.
struct Oracle {
  std::size_t k = 0, step = 1;
  std::vector<Row> rows;
};

Oracle make_oracle(const PointView& v, std::size_t k, std::size_t rows = std::numeric_limits<std::size_t>::max()) {
  Oracle o;
  o.k = k;
  o.step = rows >= v.size() ? 1 : std::max<std::size_t>(1, v.size() / rows);
  for (std::size_t i = 0; i < v.size(); i += o.step) o.rows.push_back(oracle_row(v, i, k));
  return o;
}

void expect_matches(const Oracle& o, std::size_t n, const KnnResult& res, const std::string& what) {
  const std::size_t k = o.k;
  ASSERT_EQ(res.k, k) << what;
  ASSERT_EQ(res.indices.size(), n * k) << what;
  ASSERT_EQ(res.dist2.size(), n * k) << what;
  std::size_t bad = 0;
  for (std::size_t r = 0; r < o.rows.size(); ++r) {
    const std::size_t i = r * o.step;
    for (std::size_t t = 0; t < k; ++t) {
      if (res.indices[i * k + t] != o.rows[r].idx[t] ||
          std::memcmp(&res.dist2[i * k + t], &o.rows[r].d2[t], sizeof(double)) != 0) {
        if (++bad <= 5)
          ADD_FAILURE() << what << ": point " << i << " slot " << t << " got (" << res.indices[i * k + t] << ", "
                        << res.dist2[i * k + t] << ") expected (" << o.rows[r].idx[t] << ", " << o.rows[r].d2[t] << ")";
      }
    }
  }
  EXPECT_EQ(bad, 0u) << what;
}

void expect_matches_oracle(const PointView& v, const KnnResult& res, std::size_t k, const std::string& what,
                           std::size_t rows = std::numeric_limits<std::size_t>::max()) {
  expect_matches(make_oracle(v, k, rows), v.size(), res, what);
}

void expect_identical(const KnnResult& a, const KnnResult& b, const std::string& what) {
  ASSERT_EQ(a.k, b.k) << what;
  ASSERT_EQ(a.indices.size(), b.indices.size()) << what;
  EXPECT_TRUE(a.indices == b.indices) << what;
  ASSERT_EQ(a.dist2.size(), b.dist2.size()) << what;
  EXPECT_EQ(std::memcmp(a.dist2.data(), b.dist2.data(), a.dist2.size() * sizeof(double)), 0) << what;
}

// All methods under test.
std::vector<std::pair<std::string, KnnResult>> run_all(const PointView& v, std::size_t k) {
  std::vector<std::pair<std::string, KnnResult>> out;
  lfsrecon::KnnWspdOptions w;
  w.k = k;
  w.parallel_cutoff = 512;  // exercise the parallel recursion on test sizes
  out.emplace_back("wspd", lfsrecon::knn_wspd(v, w));
  lfsrecon::KnnKdtreeOptions kd;
  kd.k = k;
  kd.morton_order = false;
  out.emplace_back("kdtree", lfsrecon::knn_kdtree(v, kd));
  kd.morton_order = true;
  out.emplace_back("kdtree-morton", lfsrecon::knn_kdtree(v, kd));
  return out;
}

void check_cloud(const Cloud& c, std::size_t k, const std::string& name,
                 std::size_t rows = std::numeric_limits<std::size_t>::max()) {
  const PointView v(c.data(), c.size() / 3);
  const Oracle o = make_oracle(v, k, rows);
  for (const auto& [method, res] : run_all(v, k)) expect_matches(o, v.size(), res, name + " k=" + std::to_string(k) + " " + method);
}

// ---- generators ---------------------------------------------------------------------------

Cloud uniform_cube(std::size_t n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Cloud c(3 * n);
  for (double& x : c) x = u(rng);
  return c;
}

Cloud sphere(std::size_t n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g;
  Cloud c;
  while (c.size() < 3 * n) {
    const double x = g(rng), y = g(rng), z = g(rng);
    const double r = std::sqrt(x * x + y * y + z * z);
    if (r < 1e-9) continue;
    c.insert(c.end(), {x / r, y / r, z / r});
  }
  return c;
}

// Area-uniform samples of a torus (R, r) by rejection on the area element (R + r cos v).
Cloud torus(std::size_t n, std::uint64_t seed, double R = 1.0, double r = 0.3) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Cloud c;
  const double two_pi = 2 * std::numbers::pi;
  while (c.size() < 3 * n) {
    const double a = two_pi * u(rng), b = two_pi * u(rng);
    if (u(rng) * (R + r) > R + r * std::cos(b)) continue;
    c.insert(c.end(), {(R + r * std::cos(b)) * std::cos(a), (R + r * std::cos(b)) * std::sin(a), r * std::sin(b)});
  }
  return c;
}

Cloud lattice3(int g, double h) {
  Cloud c;
  for (int i = 0; i < g; ++i)
    for (int j = 0; j < g; ++j)
      for (int l = 0; l < g; ++l) c.insert(c.end(), {i * h, j * h, l * h});
  return c;
}

Cloud planar_grid(int gx, int gy, double h) {
  Cloud c;
  for (int i = 0; i < gx; ++i)
    for (int j = 0; j < gy; ++j) c.insert(c.end(), {i * h, j * h, 0.0});
  return c;
}

// Every point repeated `times` times, copies interleaved through the array (not adjacent).
Cloud repeated(const Cloud& base, int times) {
  Cloud c;
  for (int t = 0; t < times; ++t) c.insert(c.end(), base.begin(), base.end());
  return c;
}

// ---- tests ----------------------------------------------------------------------------------

TEST(Knn, UniformCubeMatchesOracle) {
  for (std::size_t k : {1u, 8u, 16u, 33u}) check_cloud(uniform_cube(2000, 1 + k), k, "cube2000");
}

TEST(Knn, LargeUniformCubeMatchesOracleOnSampleAndMethodsAgree) {
  const Cloud c = uniform_cube(20000, 7);
  const PointView v(c.data(), c.size() / 3);
  const auto all = run_all(v, 16);
  expect_matches_oracle(v, all[0].second, 16, "cube20000 wspd", 400);
  for (std::size_t m = 1; m < all.size(); ++m) expect_identical(all[0].second, all[m].second, "cube20000 " + all[m].first);
}

TEST(Knn, SurfaceSamplesMatchOracle) {
  check_cloud(sphere(3000, 3), 16, "sphere3000");
  check_cloud(torus(3000, 4), 12, "torus3000");
  check_cloud(torus(3000, 5), 32, "torus3000");
}

TEST(Knn, IntegerLatticesFullOfTies) {
  check_cloud(lattice3(12, 1.0), 6, "lattice12");
  check_cloud(lattice3(12, 1.0), 18, "lattice12");
  check_cloud(lattice3(11, 0.1), 26, "lattice11 h=0.1");  // spacing not representable: rounded ties
  check_cloud(planar_grid(60, 50, 1.0), 8, "grid60x50");
  check_cloud(planar_grid(60, 50, 0.3), 20, "grid60x50 h=0.3");
}

// A lattice jittered by ~1e-9: the squared distances of a shell differ in double but round to the
// same float, so knn_wspd's float ranking of the own leaf must fall back to the exact order.
TEST(Knn, DistancesEqualInFloatButNotInDouble) {
  std::mt19937_64 rng(21);
  std::uniform_real_distribution<double> jitter(-1e-9, 1e-9);
  Cloud c = lattice3(10, 1.0);
  for (double& x : c) x += jitter(rng);
  check_cloud(c, 6, "jittered lattice10");
  check_cloud(c, 18, "jittered lattice10");
  check_cloud(c, 26, "jittered lattice10");
}

TEST(Knn, ExactDuplicates) {
  const Cloud base = uniform_cube(1200, 11);
  check_cloud(repeated(base, 2), 1, "x2");
  check_cloud(repeated(base, 2), 16, "x2");
  check_cloud(repeated(uniform_cube(300, 12), 10), 16, "x10");  // 9 copies at distance 0, then others
  check_cloud(repeated(uniform_cube(200, 13), 10), 4, "x10 k<copies");
  check_cloud(repeated(lattice3(6, 1.0), 3), 10, "lattice x3");
  Cloud same(3 * 700, 0.25);
  check_cloud(same, 16, "all identical");
  check_cloud(same, 1, "all identical");
  // One huge coincident cluster next to a sparse cloud.
  Cloud mixed = uniform_cube(500, 14);
  for (int i = 0; i < 600; ++i) mixed.insert(mixed.end(), {0.1, 0.2, 0.3});
  check_cloud(mixed, 16, "cluster+cloud");
}

TEST(Knn, TinyClouds) {
  for (std::size_t n = 0; n <= 3; ++n) {
    const Cloud c = uniform_cube(n, 20 + n);
    for (std::size_t k : {1u, 2u, 3u, 5u}) check_cloud(c, k, "tiny n=" + std::to_string(n));
  }
  for (std::size_t n : {16u, 17u, 18u, 40u}) check_cloud(uniform_cube(n, 30 + n), 16, "n=" + std::to_string(n));
  check_cloud(uniform_cube(100, 40), 150, "k>n");
}

TEST(Knn, KZeroGivesEmptyArrays) {
  const Cloud c = uniform_cube(50, 41);
  const PointView v(c.data(), 50);
  for (const auto& [method, res] : run_all(v, 0)) {
    EXPECT_EQ(res.k, 0u) << method;
    EXPECT_TRUE(res.indices.empty()) << method;
    EXPECT_TRUE(res.dist2.empty()) << method;
    EXPECT_EQ(res.size(), 0u) << method;
  }
}

TEST(Knn, FloatAndStridedViews) {
  const Cloud c = torus(3000, 50);
  std::vector<float> f(c.begin(), c.end());
  const PointView fv(f.data(), f.size() / 3);
  const Oracle fo = make_oracle(fv, 16);
  for (const auto& [method, res] : run_all(fv, 16)) expect_matches(fo, fv.size(), res, "float " + method);

  struct Rec {
    double pad0;
    double xyz[3];
    float extra;
  };
  std::vector<Rec> recs(c.size() / 3);
  for (std::size_t i = 0; i < recs.size(); ++i) recs[i] = {-1.0, {c[3 * i], c[3 * i + 1], c[3 * i + 2]}, 2.0f};
  const PointView sv(&recs[0].xyz[0], recs.size(), sizeof(Rec));
  const auto strided = run_all(sv, 16);
  const PointView dv(c.data(), c.size() / 3);
  const KnnResult dense = lfsrecon::all_knn(dv, {16, lfsrecon::KnnMethod::wspd});
  for (const auto& [method, res] : strided) expect_identical(dense, res, "strided double " + method);

  struct FRec {
    float xyz[3];
    int tag;
  };
  std::vector<FRec> frecs(f.size() / 3);
  for (std::size_t i = 0; i < frecs.size(); ++i) frecs[i] = {{f[3 * i], f[3 * i + 1], f[3 * i + 2]}, 7};
  const PointView sfv(&frecs[0].xyz[0], frecs.size(), sizeof(FRec));
  const KnnResult fdense = lfsrecon::all_knn(fv, {16, lfsrecon::KnnMethod::kdtree});
  for (const auto& [method, res] : run_all(sfv, 16)) expect_identical(fdense, res, "strided float " + method);
}

TEST(Knn, IdenticalForAnyThreadCount) {
  Cloud c = torus(12000, 60);
  const Cloud dups = repeated(uniform_cube(500, 61), 4);
  c.insert(c.end(), dups.begin(), dups.end());
  const PointView v(c.data(), c.size() / 3);
  std::vector<std::vector<std::pair<std::string, KnnResult>>> runs;
  for (int threads : {1, 2, 8}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
    runs.push_back(run_all(v, 16));
  }
  for (int threads : {1, 2, 8}) {
    tbb::task_arena arena(threads);
    runs.push_back(arena.execute([&] { return run_all(v, 16); }));
  }
  runs.push_back(run_all(v, 16));  // repeated default run: determinism
  expect_matches_oracle(v, runs[0][0].second, 16, "torus+dups wspd", 300);
  for (const auto& run : runs)
    for (const auto& [method, res] : run) expect_identical(runs[0][0].second, res, "threads " + method);
}

TEST(Knn, WspdOptionsStayExact) {
  const Cloud c = sphere(3000, 70);
  const PointView v(c.data(), c.size() / 3);
  const Oracle oracle = make_oracle(v, 10);
  for (double s : {2.0, 3.0}) {
    for (std::size_t leaf : {0u, 11u, 40u, 100u}) {  // 11 = k + 1, the smallest exact leaf
      lfsrecon::KnnWspdOptions o;
      o.k = 10;
      o.separation = s;
      o.leaf_size = leaf;
      o.parallel_cutoff = 256;
      expect_matches(oracle, v.size(), lfsrecon::knn_wspd(v, o),
                     "sphere s=" + std::to_string(s) + " leaf=" + std::to_string(leaf));
    }
  }
  lfsrecon::KnnKdtreeOptions kd;
  kd.k = 10;
  kd.leaf_max_size = 1;
  expect_matches(oracle, v.size(), lfsrecon::knn_kdtree(v, kd), "kdtree leaf 1");
}

TEST(Knn, NonFiniteInputIsRejectedWithItsIndex) {
  for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    Cloud c = uniform_cube(5000, 80);
    c[3 * 4321 + 1] = bad;
    c[3 * 4999 + 2] = bad;
    const PointView v(c.data(), c.size() / 3);
    for (auto method : {lfsrecon::KnnMethod::wspd, lfsrecon::KnnMethod::kdtree}) {
      try {
        (void)lfsrecon::all_knn(v, {8, method});
        ADD_FAILURE() << "no throw";
      } catch (const lfsrecon::Error& e) {
        EXPECT_EQ(e.code(), lfsrecon::ErrorCode::invalid_argument);
        EXPECT_NE(std::string(e.what()).find("point 4321"), std::string::npos) << e.what();
      }
    }
    lfsrecon::KnnWspdOptions w;
    w.k = 8;
    EXPECT_THROW((void)lfsrecon::knn_wspd(v, w), lfsrecon::Error);
    lfsrecon::KnnKdtreeOptions kd;
    kd.k = 8;
    EXPECT_THROW((void)lfsrecon::knn_kdtree(v, kd), lfsrecon::Error);
  }
}

TEST(Knn, BadOptionsAreRejected) {
  const Cloud c = uniform_cube(100, 90);
  const PointView v(c.data(), 100);
  lfsrecon::KnnWspdOptions w;
  w.separation = 1.5;
  EXPECT_THROW((void)lfsrecon::knn_wspd(v, w), lfsrecon::Error);
  w.separation = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW((void)lfsrecon::knn_wspd(v, w), lfsrecon::Error);
  lfsrecon::KnnKdtreeOptions kd;
  kd.leaf_max_size = 0;
  EXPECT_THROW((void)lfsrecon::knn_kdtree(v, kd), lfsrecon::Error);
}

// The invariants the exactness argument needs: leaf sizes, tight boxes, a permutation, symmetric
// near pairs, and no near pair between separated leaves.
TEST(FairSplitTree, InvariantsHold) {
  Cloud c = torus(6000, 100);
  const Cloud dups = repeated(uniform_cube(100, 101), 30);  // coincident clusters of 30
  c.insert(c.end(), dups.begin(), dups.end());
  const PointView v(c.data(), c.size() / 3);
  lfsrecon::detail::FairSplitTreeOptions o;
  o.min_leaf = 17;
  o.parallel_cutoff = 500;
  const auto t = lfsrecon::detail::build_fair_split_tree(v, o);
  ASSERT_EQ(t.size(), v.size());
  std::vector<index_t> sorted_perm = t.perm;
  std::sort(sorted_perm.begin(), sorted_perm.end());
  for (std::size_t i = 0; i < sorted_perm.size(); ++i) ASSERT_EQ(sorted_perm[i], i);
  std::size_t covered = 0;
  for (std::size_t l = 0; l < t.leaves.size(); ++l) {
    const auto& leaf = t.nodes[t.leaves[l]];
    ASSERT_TRUE(leaf.is_leaf());
    EXPECT_EQ(leaf.right, l);
    EXPECT_EQ(leaf.begin, covered);  // leaves tile the point order
    covered = leaf.end;
    EXPECT_GE(leaf.size(), o.min_leaf);
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (index_t i = leaf.begin; i < leaf.end; ++i) {
      const double p[3] = {t.x[i], t.y[i], t.z[i]};
      for (int d = 0; d < 3; ++d) {
        EXPECT_EQ(p[d], v.coord(t.perm[i], d));
        lo[d] = std::min(lo[d], p[d]), hi[d] = std::max(hi[d], p[d]);
      }
    }
    for (int d = 0; d < 3; ++d) EXPECT_TRUE(lo[d] == leaf.lo[d] && hi[d] == leaf.hi[d]) << "box not tight";
  }
  EXPECT_EQ(covered, v.size());
  const auto np = lfsrecon::detail::near_leaf_pairs(t, 2.0, 500);
  std::set<std::pair<index_t, index_t>> pairs;
  for (std::size_t a = 0; a < t.leaves.size(); ++a) {
    double prev = -1;
    for (index_t e = np.offsets[a]; e < np.offsets[a + 1]; ++e) {
      const index_t b = np.partners[e];
      EXPECT_NE(b, a);
      const double bd = lfsrecon::detail::box_distance2(t.nodes[t.leaves[a]], t.nodes[t.leaves[b]]);
      EXPECT_GE(bd, prev) << "partners not sorted by box distance";
      prev = bd;
      pairs.emplace(static_cast<index_t>(a), b);
    }
  }
  const auto diam2 = [](const lfsrecon::detail::FstNode& n) {
    const double ex = n.hi[0] - n.lo[0], ey = n.hi[1] - n.lo[1], ez = n.hi[2] - n.lo[2];
    return ex * ex + ey * ey + ez * ez;
  };
  const auto separated = [&](std::size_t a, std::size_t b) {
    const auto& na = t.nodes[t.leaves[a]];
    const auto& nb = t.nodes[t.leaves[b]];
    return lfsrecon::detail::box_distance2(na, nb) > std::max(diam2(na), diam2(nb));
  };
  for (const auto& [a, b] : pairs) EXPECT_FALSE(separated(a, b)) << "separated leaves listed as near pair";
  for (const auto& [a, b] : pairs) EXPECT_TRUE(pairs.count({b, a})) << "near pairs not symmetric";
  // Brute-force check of the decomposition's coverage: every pair of leaves that is not
  // separated as leaves must be a near pair (a separated ancestor pair implies the leaves are
  // separated as well, since boxes shrink).
  std::size_t missing = 0;
  for (std::size_t a = 0; a < t.leaves.size(); ++a) {
    for (std::size_t b = a + 1; b < t.leaves.size(); ++b) {
      if (!separated(a, b) && !pairs.count({static_cast<index_t>(a), static_cast<index_t>(b)})) ++missing;
    }
  }
  EXPECT_EQ(missing, 0u);
}

TEST(FairSplitTree, SkewedInputKeepsLeafSizes) {
  // Geometrically spaced points: every midpoint split is unbalanced (median fallback, depth cap).
  Cloud c;
  double x = 1.0;
  for (int i = 0; i < 2000; ++i, x *= 0.96) c.insert(c.end(), {x, 0.5 * x, 0.0});
  check_cloud(c, 16, "geometric");
  const PointView v(c.data(), c.size() / 3);
  lfsrecon::detail::FairSplitTreeOptions o;
  o.min_leaf = 17;
  const auto t = lfsrecon::detail::build_fair_split_tree(v, o);
  for (index_t id : t.leaves) EXPECT_GE(t.nodes[id].size(), 17u);
}

// Extreme scales: beyond ~1e150 the squared distances overflow to inf and below ~1e-150 they
// underflow to 0, so every candidate ties and rows came out in index order. Both methods now work
// on an exactly scaled copy: the same neighbours as the unscaled cloud, and where the true squared
// distance is a double (2^±400) exactly the unscaled one times 2^±800.
TEST(Knn, ExtremeScalesGiveTheUnscaledNeighbours) {
  const Cloud ref = torus(3000, 131);
  const PointView rv(ref.data(), ref.size() / 3);
  for (const auto method : {lfsrecon::KnnMethod::wspd, lfsrecon::KnnMethod::kdtree}) {
    const KnnResult base = lfsrecon::all_knn(rv, {16, method});
    for (const double s : {0x1p400, 0x1p-400, 1e200, 1e-200}) {
      Cloud c = ref;
      for (double& x : c) x *= s;
      const KnnResult r = lfsrecon::all_knn(PointView(c.data(), c.size() / 3), {16, method});
      EXPECT_EQ(r.indices, base.indices) << "scale " << s;
      if (s == 0x1p400 || s == 0x1p-400) {
        std::size_t off = 0;
        for (std::size_t i = 0; i < r.dist2.size(); ++i) off += r.dist2[i] != s * s * base.dist2[i];
        EXPECT_EQ(off, 0u) << "scale " << s;
      }
    }
  }
}

// Near pairs are buffered while they fit a budget and found by two traversals (count, fill) past
// it: both ways must give the same CSR, on a surface (few pairs per point) and in a volume (many),
// for any thread count. Budget 0 forces the two traversals; 1e9 bytes per point never leaves the
// buffers. Borrowed memory (knn_wspd lends its distance output) comes first: none, a few chunks
// then owned ones or the second traversal, or room for every pair.
TEST(FairSplitTree, NearPairsSameWithAndWithoutBuffers) {
  for (const auto& [cloud, name] : {std::pair{torus(20000, 121), "torus"}, std::pair{uniform_cube(20000, 122), "cube"}}) {
    const PointView v(cloud.data(), cloud.size() / 3);
    lfsrecon::detail::FairSplitTreeOptions o;
    o.min_leaf = 17;
    o.parallel_cutoff = 600;
    const auto t = lfsrecon::detail::build_fair_split_tree(v, o);
    const auto buffered = lfsrecon::detail::near_leaf_pairs(t, 2.0, 600, 1e9);
    ASSERT_GT(buffered.partners.size(), t.leaves.size()) << name;
    for (int threads : {1, 2, 8}) {
      tbb::task_arena arena(threads);
      arena.execute([&] {
        for (const double budget : {0.0, 1.0, 10.0}) {
          for (const std::size_t lent : {std::size_t{0}, std::size_t{1000}, buffered.partners.size()}) {
            std::vector<double> borrowed(lent, -1.0);
            const auto np = lfsrecon::detail::near_leaf_pairs(t, 2.0, 600, budget, borrowed);
            const std::string what = std::string(name) + " budget " + std::to_string(budget) + " lent " +
                                     std::to_string(lent) + " threads " + std::to_string(threads);
            EXPECT_EQ(np.offsets, buffered.offsets) << what;
            EXPECT_EQ(np.partners, buffered.partners) << what;
          }
        }
      });
    }
  }
}

// The kNN kernel stops at the first partner whose rounded box distance exceeds its bound, which
// is exact only if the rows are sorted by that rounding and the rounding never exceeds the distance.
TEST(FairSplitTree, NearPairRowsSortedByRoundedDownBoxDistance) {
  using lfsrecon::detail::floor_to_float;
  std::mt19937_64 g(131);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int i = 0; i < 100000; ++i) {
    const double d = std::ldexp(u(g), static_cast<int>(g() % 200) - 100);
    const float f = floor_to_float(d);
    ASSERT_LE(static_cast<double>(f), d) << d;
    ASSERT_GT(static_cast<double>(std::nextafter(f, INFINITY)), d) << d;  // the largest such float
    ASSERT_LE(floor_to_float(d * 0.75), f) << d;                           // monotone
  }
  EXPECT_EQ(floor_to_float(0.0), 0.0f);
  EXPECT_EQ(floor_to_float(0.25), 0.25f);
  EXPECT_EQ(floor_to_float(INFINITY), INFINITY);
  Cloud lattice;  // integer lattice: many leaves at equal box distances, so the id order is exercised
  for (int x = 0; x < 30; ++x)
    for (int y = 0; y < 30; ++y)
      for (int z = 0; z < 30; ++z) lattice.insert(lattice.end(), {double(x), double(y), double(z)});
  std::size_t ties = 0;
  for (const Cloud& cloud : {uniform_cube(20000, 132), lattice}) {
    const PointView v(cloud.data(), cloud.size() / 3);
    lfsrecon::detail::FairSplitTreeOptions o;
    o.min_leaf = 17;
    const auto t = lfsrecon::detail::build_fair_split_tree(v, o);
    const auto np = lfsrecon::detail::near_leaf_pairs(t, 2.0, 600);
    ASSERT_GT(np.partners.size(), t.leaves.size());
    for (std::size_t a = 0; a < t.leaves.size(); ++a) {
      const auto& na = t.nodes[t.leaves[a]];
      for (auto e = np.offsets[a] + 1; e < np.offsets[a + 1]; ++e) {
        const float d0 = floor_to_float(lfsrecon::detail::box_distance2(na, t.nodes[t.leaves[np.partners[e - 1]]]));
        const float d1 = floor_to_float(lfsrecon::detail::box_distance2(na, t.nodes[t.leaves[np.partners[e]]]));
        ASSERT_LE(d0, d1) << "leaf " << a << " entry " << e;
        if (d0 == d1) {
          ASSERT_LT(np.partners[e - 1], np.partners[e]) << "leaf " << a << " entry " << e;
          ++ties;
        }
      }
    }
  }
  EXPECT_GT(ties, 0u);
}

// knn_wspd fills its output arrays beside the tree build; knn_from_tree (the query phase alone)
// allocates them itself: both paths must give the same bytes, and a tree whose leaves are too small
// for k is refused.
TEST(FairSplitTree, QueryPhaseAloneMatchesKnnWspd) {
  Cloud c = torus(8000, 110);
  const Cloud dups = repeated(uniform_cube(200, 111), 5);
  c.insert(c.end(), dups.begin(), dups.end());
  const PointView v(c.data(), c.size() / 3);
  for (std::size_t k : {4u, 16u}) {
    lfsrecon::detail::FairSplitTreeOptions o;
    o.min_leaf = k + 1;
    o.parallel_cutoff = 700;
    const auto t = lfsrecon::detail::build_fair_split_tree(v, o);
    const auto np = lfsrecon::detail::near_leaf_pairs(t, 2.0, 700);
    const KnnResult alone = lfsrecon::detail::knn_from_tree(t, np, k);
    lfsrecon::KnnWspdOptions w;
    w.k = k;
    w.parallel_cutoff = 700;
    expect_identical(lfsrecon::knn_wspd(v, w), alone, "knn_from_tree k=" + std::to_string(k));
    if (k == 16) expect_matches_oracle(v, alone, k, "knn_from_tree", 200);
    EXPECT_THROW((void)lfsrecon::detail::knn_from_tree(t, np, k + 1), lfsrecon::Error);
  }
}

// The query kernel's two builds (AVX2 where this CPU has it, and the portable baseline) must give
// the same bytes, equal to the oracle, on clouds full of ties: a lattice and a planar grid (many
// equal distances), a jittered lattice (equal floats of distinct doubles, the own-leaf rank
// fallback), 70 coincident copies per site (zero-extent leaves of more than 64 points, so more than
// one 64-query mask block) and a cube; leaf sizes that are no multiple of the vector widths and
// leaves at the end of the arrays exercise the masked lanes past a leaf. On a CPU without AVX2 both
// calls run the baseline and the oracle check still applies.
TEST(FairSplitTree, KernelBuildsGiveTheSameBytes) {
  std::mt19937_64 rng(31);
  std::uniform_real_distribution<double> jitter(-1e-9, 1e-9);
  Cloud jittered = lattice3(11, 1.0);
  for (double& x : jittered) x += jitter(rng);
  const std::vector<std::pair<std::string, Cloud>> clouds = {
      {"lattice12", lattice3(12, 1.0)},        {"grid60x50", planar_grid(60, 50, 0.5)},
      {"jittered lattice11", jittered},        {"70 copies of 40", repeated(uniform_cube(40, 32), 70)},
      {"cube6000", uniform_cube(6000, 33)}};
  for (const auto& [name, c] : clouds) {
    const PointView v(c.data(), c.size() / 3);
    for (const std::size_t k : {1u, 7u, 16u, 33u}) {
      for (const std::size_t min_leaf : {k + 1, k + 1 + k / 4, std::size_t{70}}) {
        lfsrecon::detail::FairSplitTreeOptions o;
        o.min_leaf = std::max(min_leaf, k + 1);
        o.parallel_cutoff = 900;
        const auto t = lfsrecon::detail::build_fair_split_tree(v, o);
        const auto np = lfsrecon::detail::near_leaf_pairs(t, 2.0, 900);
        const std::string what = name + " k=" + std::to_string(k) + " min_leaf=" + std::to_string(o.min_leaf);
        const KnnResult base = lfsrecon::detail::knn_from_tree(t, np, k, lfsrecon::detail::KnnKernel::baseline);
        const KnnResult automatic = lfsrecon::detail::knn_from_tree(t, np, k, lfsrecon::detail::KnnKernel::automatic);
        expect_identical(automatic, base, what + " automatic vs baseline");
        expect_matches_oracle(v, base, k, what + " baseline", 250);
      }
    }
  }
}

}  // namespace
