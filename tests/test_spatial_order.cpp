// spatial_order (core/spatial_order.hpp): a permutation, local (consecutive points are near),
// a function of the coordinates only (a shuffled input gives the same sequence of points), exact
// duplicates in input order, non-finite points last, the same for any thread count, safe at
// the ends of the double range, and as local beside a far outlier as without it.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <vector>

#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/core/spatial_order.hpp"

namespace {
using namespace lfsrecon;

// A 120 x 120 grid on a tilted plane (spacing 0.01), in a seeded random order.
std::vector<double> shuffled_grid(unsigned seed) {
  std::vector<double> xyz;
  for (int i = 0; i < 120; ++i)
    for (int j = 0; j < 120; ++j) xyz.insert(xyz.end(), {0.01 * i, 0.01 * j, 0.003 * i + 0.002 * j});
  std::vector<std::size_t> perm(xyz.size() / 3);
  std::iota(perm.begin(), perm.end(), std::size_t{0});
  std::mt19937_64 rng(seed);
  std::shuffle(perm.begin(), perm.end(), rng);
  std::vector<double> out(xyz.size());
  for (std::size_t i = 0; i < perm.size(); ++i) std::copy_n(xyz.begin() + 3 * perm[i], 3, out.begin() + 3 * i);
  return out;
}

bool is_permutation_of_n(std::vector<index_t> order, std::size_t n) {
  std::sort(order.begin(), order.end());
  for (std::size_t i = 0; i < order.size(); ++i)
    if (order[i] != i) return false;
  return order.size() == n;
}

double mean_step(const std::vector<double>& xyz, const std::vector<index_t>& order) {
  double sum = 0;
  for (std::size_t i = 1; i < order.size(); ++i) {
    double d2 = 0;
    for (int d = 0; d < 3; ++d) d2 += std::pow(xyz[3 * order[i] + d] - xyz[3 * order[i - 1] + d], 2);
    sum += std::sqrt(d2);
  }
  return sum / static_cast<double>(order.size() - 1);
}

TEST(SpatialOrder, IsAPermutationWithShortSteps) {
  const std::vector<double> xyz = shuffled_grid(1);
  const PointView v(xyz.data(), xyz.size() / 3);
  const std::vector<index_t> order = spatial_order(v);
  ASSERT_TRUE(is_permutation_of_n(order, v.size()));
  std::vector<index_t> identity(v.size());
  std::iota(identity.begin(), identity.end(), index_t{0});
  // The shuffled order steps ~0.4 on average; a Z-order curve over the grid a small multiple of the
  // spacing (0.0102 here along the plane).
  const double step = mean_step(xyz, order);
  EXPECT_LT(step, 3 * 0.0102) << "mean step " << step;
  EXPECT_GT(mean_step(xyz, identity), 10 * step);
}

TEST(SpatialOrder, DependsOnTheCoordinatesOnly) {
  const std::vector<double> a = shuffled_grid(1), b = shuffled_grid(2);
  const std::vector<index_t> oa = spatial_order(PointView(a.data(), a.size() / 3));
  const std::vector<index_t> ob = spatial_order(PointView(b.data(), b.size() / 3));
  ASSERT_EQ(oa.size(), ob.size());
  for (std::size_t i = 0; i < oa.size(); ++i)
    for (int d = 0; d < 3; ++d) ASSERT_EQ(a[3 * oa[i] + d], b[3 * ob[i] + d]) << i;
}

TEST(SpatialOrder, PointsInOneCellAreOrderedByCoordinatesThenIndex) {
  // Within 1e-12 of each other: one cell of the 2^21 grid over a unit cube.
  std::vector<double> xyz = {0, 0, 0, 1, 1, 1};
  const double e = 1e-12;
  xyz.insert(xyz.end(), {3 * e, 0, 0, e, 2 * e, 0, e, e, 0, 3 * e, 0, 0, e, e, 0});  // points 2..6
  const std::vector<index_t> order = spatial_order(PointView(xyz.data(), xyz.size() / 3));
  const std::vector<index_t> expected = {0, 4, 6, 3, 2, 5, 1};  // x, then y; duplicates 4/6 and 2/5 by index
  EXPECT_EQ(order, expected);
}

TEST(SpatialOrder, NonFinitePointsComeLastInInputOrder) {
  std::vector<double> xyz = shuffled_grid(3);
  xyz.resize(3 * 500);
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  const std::vector<index_t> bad = {7, 100, 101, 499};
  xyz[3 * 7] = nan, xyz[3 * 100 + 1] = inf, xyz[3 * 101 + 2] = -inf, xyz[3 * 499] = nan;
  const std::vector<index_t> order = spatial_order(PointView(xyz.data(), 500));
  ASSERT_TRUE(is_permutation_of_n(order, 500));
  EXPECT_EQ(std::vector<index_t>(order.end() - 4, order.end()), bad);
  std::vector<double> all_nan(30, nan);
  const std::vector<index_t> o2 = spatial_order(PointView(all_nan.data(), 10));
  std::vector<index_t> identity(10);
  std::iota(identity.begin(), identity.end(), index_t{0});
  EXPECT_EQ(o2, identity);
}

// One far point shrinks the grid into one or a few cells of the outlier's cube. Their runs are
// re-coded over their own cubes, so the grid stays as local as alone (coordinate order within a
// cell would step ~1.2 / 120 rows = a whole row per point); with the outlier at +1e7 the grid
// lies in the first cell (its side is 1e7 / 2^21 = 4.8 > 1.2) and keeps exactly its order.
TEST(SpatialOrder, AFarOutlierKeepsTheRestLocal) {
  const std::vector<double> grid = shuffled_grid(5);
  const std::size_t n = grid.size() / 3;
  const std::vector<index_t> alone = spatial_order(PointView(grid.data(), n));
  for (const double far : {1e7, -1e12, 1e300}) {
    std::vector<double> xyz = grid;
    xyz.insert(xyz.end(), {far, far, 0.5 * far});
    const std::vector<index_t> order = spatial_order(PointView(xyz.data(), n + 1));
    ASSERT_TRUE(is_permutation_of_n(order, n + 1));
    std::vector<index_t> rest;
    for (index_t i : order)
      if (i != n) rest.push_back(i);
    if (far == 1e7) {
      EXPECT_EQ(rest, alone);
    }
    EXPECT_LT(mean_step(grid, rest), 3 * 0.0102) << "outlier at " << far;
  }
}

TEST(SpatialOrder, SameForAnyThreadCount) {
  const std::vector<double> xyz = shuffled_grid(4);
  const PointView v(xyz.data(), xyz.size() / 3);
  const std::vector<index_t> ref = run_with_threads(1, [&] { return spatial_order(v); });
  for (int t : {2, 3, 8}) EXPECT_EQ(run_with_threads(t, [&] { return spatial_order(v); }), ref) << t << " threads";
}

TEST(SpatialOrder, ExtremeCoordinatesStayOrdered) {
  // Collinear points spanning almost the whole double range: the order is by x.
  const double big = std::numeric_limits<double>::max();
  std::vector<double> xyz = {0.9 * big, 0, 0, -0.9 * big, 0, 0, 0, 0, 0, 0.5 * big, 0, 0, -1e300, 0, 0};
  const std::vector<index_t> order = spatial_order(PointView(xyz.data(), 5));
  EXPECT_EQ(order, (std::vector<index_t>{1, 4, 2, 3, 0}));
  EXPECT_TRUE(spatial_order(PointView(xyz.data(), 0)).empty());
}

}  // namespace
