// Unit tests of clean/clean_points.hpp: exact and near duplicate classes (representatives chosen
// from coordinates, not positions), outlier flags on clean and contaminated samples, the chained
// clean_points and its index bookkeeping, and bit-identical results for 1, 2 and 8 threads.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <random>
#include <vector>

#include <tbb/task_arena.h>

#include "lfsrecon/clean/clean_points.hpp"
#include "lfsrecon/core/error.hpp"
#include "lfsrecon/knn/knn.hpp"
#include "lfsrecon/sample/surface_sample.hpp"

namespace {
using namespace lfsrecon;
using Vec3 = Eigen::Vector3d;

struct Pts {
  std::vector<double> xyz;
  std::size_t size() const { return xyz.size() / 3; }
  PointView view() const { return PointView(xyz.data(), size()); }
  Vec3 p(std::size_t i) const { return {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]}; }
  void add(const Vec3& x) { xyz.insert(xyz.end(), {x[0], x[1], x[2]}); }
};

// Jittered square grid of spacing h on the plane z = 0, m x m points.
Pts grid(int m, double h, std::uint64_t seed = 1) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-0.2 * h, 0.2 * h);
  Pts p;
  for (int j = 0; j < m; ++j)
    for (int i = 0; i < m; ++i) p.add({i * h + u(rng), j * h + u(rng), 0.0});
  return p;
}

Pts sphere_sample(std::size_t n, std::uint64_t seed = 3) {
  SampleOptions o;
  o.n = n;
  o.sampling = Sampling::blue;
  o.seed = seed;
  o.compute_sampling_radius = false;
  Pts p;
  p.xyz = sample_surface({Shape::sphere}, o).cloud.xyz;
  return p;
}

KnnResult knn16(const Pts& p) { return all_knn(p.view(), KnnOptions{}); }

// Extreme scales: at 1e-200 every squared distance underflowed to 0 (4999 of 5000 points merged
// as duplicates), at 1e200 the tolerances overflowed (inf <= inf). The cleaning runs on an exactly
// scaled copy: the same verdicts as at scale 1, the kept coordinates the input's.
TEST(CleanPoints, ExtremeScalesGiveTheUnscaledVerdicts) {
  const Pts ref = sphere_sample(5000);
  const CleanResult base = clean_points(ref.view(), KnnOptions{}, CleanOptions{});
  for (const double s : {1e200, 1e-200}) {
    Pts p = ref;
    for (double& c : p.xyz) c *= s;
    const CleanResult r = clean_points(p.view(), KnnOptions{}, CleanOptions{});
    EXPECT_EQ(r.duplicates, base.duplicates) << s;
    EXPECT_EQ(r.outliers, base.outliers) << s;
    EXPECT_EQ(r.kept, base.kept) << s;
    const PointView kept = r.kept_points(p.view());
    ASSERT_EQ(kept.size(), r.kept.size());
    for (std::size_t j = 0; j < kept.size(); ++j)
      for (int d = 0; d < 3; ++d) ASSERT_EQ(kept.coord(j, d), p.view().coord(r.kept[j], d));
  }
}

TEST(ExactDuplicates, NoTwinsAllocatesNothing) {
  const Pts p = grid(30, 0.1);
  const DuplicateClasses d = exact_duplicates(p.view());
  EXPECT_TRUE(d.representative.empty());
  EXPECT_EQ(d.duplicates, 0u);
}

TEST(ExactDuplicates, ClassesAndSmallestIndexAsRepresentative) {
  Pts p;
  p.add({1, 2, 3});   // 0
  p.add({4, 5, 6});   // 1
  p.add({1, 2, 3});   // 2 -> 0
  p.add({0.0, 0, 1}); // 3
  p.add({-0.0, 0, 1});// 4 -> 3: -0 and +0 are one position
  p.add({4, 5, 6});   // 5 -> 1
  p.add({1, 2, 3});   // 6 -> 0
  p.add({1, 2, std::nextafter(3.0, 4.0)});  // 7: one ulp off is not an exact twin
  const DuplicateClasses d = exact_duplicates(p.view());
  ASSERT_EQ(d.representative.size(), p.size());
  EXPECT_EQ(d.representative, (std::vector<index_t>{0, 1, 0, 3, 3, 1, 0, 7}));
  EXPECT_EQ(d.duplicates, 4u);
}

TEST(ExactDuplicates, TenCopiesOfEveryPointInAnyOrder) {
  const Pts base = grid(40, 0.05);
  Pts p;
  for (int c = 0; c < 10; ++c) p.xyz.insert(p.xyz.end(), base.xyz.begin(), base.xyz.end());
  std::vector<index_t> perm(p.size());
  std::iota(perm.begin(), perm.end(), index_t{0});
  std::shuffle(perm.begin(), perm.end(), std::mt19937_64(9));
  Pts s;
  for (index_t i : perm) s.add(p.p(i));
  const DuplicateClasses d = exact_duplicates(s.view());
  ASSERT_EQ(d.representative.size(), s.size());
  EXPECT_EQ(d.duplicates, 9 * base.size());
  std::vector<std::size_t> members(s.size(), 0);
  for (std::size_t i = 0; i < s.size(); ++i) {
    const index_t r = d.representative[i];
    ASSERT_LE(r, i) << "the representative is the smallest index of its class";
    EXPECT_EQ(s.p(r), s.p(i));
    EXPECT_EQ(d.representative[r], r);
    ++members[r];
  }
  for (std::size_t i = 0; i < s.size(); ++i) EXPECT_TRUE(members[i] == 0 || members[i] == 10) << i;
}

TEST(NearDuplicates, UlpTwinsMergeToTheSmallestCoordinates) {
  const Pts base = grid(30, 0.1);
  Pts p = base;
  for (std::size_t i = 0; i < base.size(); ++i) {
    const Vec3 q = base.p(i);
    p.add({std::nextafter(q[0], -5.0), q[1], std::nextafter(q[2], 5.0)});  // smaller x: this twin represents
  }
  const DuplicateClasses d = near_duplicates(p.view(), knn16(p));
  ASSERT_EQ(d.representative.size(), p.size());
  EXPECT_EQ(d.duplicates, base.size());
  for (std::size_t i = 0; i < base.size(); ++i) {
    EXPECT_EQ(d.representative[i], base.size() + i);
    EXPECT_EQ(d.representative[base.size() + i], base.size() + i);
  }
}

TEST(NearDuplicates, ChainsFormOneClassAndCloseButDistinctPointsStay) {
  Pts p = grid(20, 0.1);
  const std::size_t n0 = p.size();
  // A chain of three points 1e-9 apart (1e-8 of the spacing): one class.
  p.add({0.55, 0.55, 0.01});
  p.add({0.55 + 1e-9, 0.55, 0.01});
  p.add({0.55 + 2e-9, 0.55, 0.01});
  // A point 1e-3 spacings from a grid point: close, but a sample, not a duplicate.
  p.add(p.p(50) + Vec3(1e-4, 0, 0));
  const DuplicateClasses d = near_duplicates(p.view(), knn16(p));
  ASSERT_EQ(d.representative.size(), p.size());
  EXPECT_EQ(d.duplicates, 2u);
  EXPECT_EQ(d.representative[n0], n0);
  EXPECT_EQ(d.representative[n0 + 1], n0);
  EXPECT_EQ(d.representative[n0 + 2], n0);
  EXPECT_EQ(d.representative[n0 + 3], n0 + 3);
  EXPECT_EQ(d.representative[50], 50u);
}

TEST(NearDuplicates, FarFromTheOriginUlpsCountNotSpacing) {
  // 1e7 offset, 1 mm spacing: one ulp (1.9e-9) is 1.9e-6 spacings, beyond the relative bound alone.
  Pts p = grid(20, 1e-3);
  for (double& c : p.xyz) c += 1e7;
  const std::size_t n0 = p.size();
  const DuplicateClasses none = near_duplicates(p.view(), knn16(p));
  EXPECT_EQ(none.duplicates, 0u) << "mm-spaced points far from the origin are distinct";
  p.add({std::nextafter(p.xyz[0], 2e7), p.xyz[1], p.xyz[2]});
  const DuplicateClasses d = near_duplicates(p.view(), knn16(p));
  ASSERT_EQ(d.representative.size(), p.size());
  EXPECT_EQ(d.duplicates, 1u);
  EXPECT_EQ(d.representative[n0], 0u);
}

TEST(NearDuplicates, MismatchedKnnIsAnError) {
  const Pts p = grid(10, 0.1), q = grid(11, 0.1);
  EXPECT_THROW((void)near_duplicates(p.view(), knn16(q)), Error);
  EXPECT_THROW((void)find_outliers(p.view(), knn16(q)), Error);
}

std::size_t count_flags(const std::vector<OutlierKind>& k) {
  return static_cast<std::size_t>(std::count_if(k.begin(), k.end(), [](OutlierKind x) { return x != OutlierKind::none; }));
}

TEST(FindOutliers, CleanSurfacesHaveNone) {
  const Pts s = sphere_sample(6000);
  EXPECT_EQ(count_flags(find_outliers(s.view(), knn16(s))), 0u) << "sphere";
  const Pts g = grid(60, 0.02);
  EXPECT_EQ(count_flags(find_outliers(g.view(), knn16(g))), 0u) << "planar square, corners included";
  Pts line;
  for (int i = 0; i < 500; ++i) line.add(Vec3(1, 2, 3) + (i * 1e-3) * Vec3(0.3, -0.5, 0.8));
  EXPECT_EQ(count_flags(find_outliers(line.view(), knn16(line))), 0u) << "collinear: no plane, no judgement";
  // Spacing growing 30-fold across the sheet (density 1000:1): legal, nothing flagged.
  Pts d;
  for (int j = 0; j < 60; ++j)
    for (int i = 0; i < 170; ++i) {
      const double u = 0.02 * i + 0.003 * ((j * 7 + i * 3) % 5), v = 0.02 * j;
      d.add({std::exp(u) * std::cos(v), std::exp(u) * std::sin(v), 0});
    }
  EXPECT_EQ(count_flags(find_outliers(d.view(), knn16(d))), 0u) << "density varying 1000:1";
}

TEST(FindOutliers, FarAndOffSurfacePointsAreFlagged) {
  Pts s = sphere_sample(6000);
  const std::size_t n0 = s.size();
  s.add({1000.0, 0.5, -0.25});         // isolated: 1000 radii away
  s.add(s.p(10).normalized() * 1.12);  // about 2.5 spacings above the sphere
  s.add(s.p(20).normalized() * 0.5);   // deep inside
  const std::vector<OutlierKind> k = find_outliers(s.view(), knn16(s));
  EXPECT_EQ(k[n0], OutlierKind::isolated);
  EXPECT_NE(k[n0 + 1], OutlierKind::none);
  EXPECT_NE(k[n0 + 2], OutlierKind::none);
  EXPECT_EQ(count_flags(k), 3u) << "no surface point flagged";
}

// Pairs of outliers 5 and 6 spacings above the sphere, 4 spacings apart: each sees a small patch
// of the sphere below plus the other, which turns its own PCA plane to contain the normal. The
// sphere points' planes (they do not see the pair) vote them off. (Without the vote,
// vote_fraction = 1: 19 of the 48 flagged.)
TEST(FindOutliers, PairsHidingEachOtherAreFlaggedByTheNeighboursPlanes) {
  SampleOptions o;
  o.n = 6000;
  o.sampling = Sampling::blue;
  o.seed = 3;
  o.compute_sampling_radius = false;
  const SurfaceSample ss = sample_surface({Shape::sphere}, o);
  Pts s;
  s.xyz = ss.cloud.xyz;
  const double h = ss.spacing;
  const std::size_t n0 = s.size();
  for (std::size_t c = 0; c < 24; ++c) {
    const Vec3 a = s.p(c * 250).normalized();
    const Vec3 t = a.cross(std::abs(a[0]) < 0.9 ? Vec3(1, 0, 0) : Vec3(0, 1, 0)).normalized();
    s.add(a * (1 + 5 * h));
    s.add((a + 4 * h * t).normalized() * (1 + 6 * h));
  }
  const std::vector<OutlierKind> k = find_outliers(s.view(), knn16(s));
  std::size_t flagged = 0;
  for (std::size_t i = n0; i < s.size(); ++i) flagged += k[i] != OutlierKind::none;
  EXPECT_EQ(flagged, s.size() - n0);
  EXPECT_EQ(count_flags(k), s.size() - n0) << "no sphere point flagged";
}

// Points in the plane of a jittered grid, 4-4.5 spacings outside its edges and corner: each one's
// row is a patch of the grid's border none of whose members has it within its own 16th-neighbour
// distance (about 3 spacings at the border). Before the beside-a-sheet test none was flagged: its
// 16th distance is < 3x the smallest within two hops, and it lies in the planes of its row. The
// grid itself, a density step 16:1 in the same plane (a sparse grid of 4x the spacing abutting it,
// whose border points see their own grid's points and are in their rows) and the default
// beside_fraction < 0 (the test off) leave everything in.
TEST(FindOutliers, PointsBesideADenserSheetInItsPlaneAreFlagged) {
  const double h = 0.02;
  Pts g = grid(60, h);
  const std::size_t n0 = g.size();
  const std::vector<Vec3> beside = {{-4 * h, 30 * h, 0}, {63.5 * h, 20 * h, 0}, {40 * h, -4.5 * h, 0},
                                    {25 * h, 63 * h, 0}, {-3 * h, -3 * h, 0}};
  for (const Vec3& x : beside) g.add(x);
  OutlierOptions on;
  on.beside_fraction = 1.0 / 16;
  const std::vector<OutlierKind> k = find_outliers(g.view(), knn16(g), on);
  for (std::size_t i = n0; i < g.size(); ++i) EXPECT_EQ(k[i], OutlierKind::isolated) << "point " << i - n0;
  EXPECT_EQ(count_flags(k), beside.size()) << "no grid point flagged";
  EXPECT_EQ(count_flags(find_outliers(g.view(), knn16(g))), 0u) << "without the test (the default): none (the case needs it)";

  Pts step = grid(60, h);
  for (int j = 0; j < 15; ++j)
    for (int i = 1; i <= 10; ++i) step.add({-4 * h * i, 4 * h * j + h / 2, 0});
  EXPECT_EQ(count_flags(find_outliers(step.view(), knn16(step), on)), 0u) << "density step 16:1";
}

TEST(FindOutliers, DisabledByOptionsInCleanPoints) {
  Pts s = sphere_sample(3000);
  s.add({1000.0, 0.5, -0.25});
  CleanOptions o;
  o.outliers.enabled = false;
  const CleanResult r = clean_points(s.view(), KnnOptions{}, o);
  EXPECT_EQ(r.outliers, 0u);
  EXPECT_EQ(r.kept.size(), s.size());
  o.outliers.enabled = true;
  EXPECT_EQ(clean_points(s.view(), KnnOptions{}, o).outliers, 1u);
}

TEST(CleanPoints, RolesKeptAndKnnAgree) {
  Pts s = sphere_sample(4000);
  const std::size_t n0 = s.size();
  s.add(s.p(7));                                                     // exact twin of 7
  s.add({std::nextafter(s.xyz[3 * 9], 9.0), s.xyz[3 * 9 + 1], s.xyz[3 * 9 + 2]});  // near twin of 9
  s.add({50.0, 50.0, 50.0});                                         // outlier...
  s.add({50.0, 50.0, 50.0});                                         // ...and its exact twin
  const CleanResult r = clean_points(s.view(), KnnOptions{}, {});
  ASSERT_EQ(r.role.size(), s.size());
  EXPECT_EQ(r.role[n0], PointRole::duplicate);
  EXPECT_EQ(r.role[n0 + 1], PointRole::duplicate);
  EXPECT_EQ(r.role[n0 + 2], PointRole::outlier);
  EXPECT_EQ(r.role[n0 + 3], PointRole::outlier) << "a twin of an outlier is an outlier";
  EXPECT_EQ(r.duplicates, 2u);
  EXPECT_EQ(r.outliers, 2u);
  EXPECT_EQ(r.diagnostics.exact_duplicates, 2u);
  EXPECT_EQ(r.diagnostics.near_duplicates, 1u);
  EXPECT_EQ(r.diagnostics.knn_passes, 2u);
  ASSERT_EQ(r.kept.size(), n0);
  EXPECT_TRUE(std::is_sorted(r.kept.begin(), r.kept.end()));
  for (std::size_t j = 0; j < r.kept.size(); ++j) EXPECT_EQ(r.role[r.kept[j]], PointRole::kept);
  // The rows are those of the kept points, recomputed.
  const PointView kv = r.kept_points(s.view());
  ASSERT_EQ(kv.size(), n0);
  for (std::size_t j = 0; j < n0; ++j) ASSERT_EQ(kv.point(j), s.p(r.kept[j]));
  const KnnResult ref = all_knn(kv, KnnOptions{});
  EXPECT_EQ(r.knn.indices, ref.indices);
  EXPECT_EQ(r.knn.dist2, ref.dist2);
}

TEST(CleanPoints, CleanInputIsOnePassAndNoCopy) {
  const Pts s = sphere_sample(3000);
  const CleanResult r = clean_points(s.view(), KnnOptions{}, {});
  EXPECT_EQ(r.duplicates + r.outliers, 0u);
  EXPECT_EQ(r.diagnostics.knn_passes, 1u);
  EXPECT_TRUE(r.xyz.empty());
  EXPECT_EQ(r.kept_points(s.view()).data(), s.view().data());
  EXPECT_EQ(r.knn.indices, all_knn(s.view(), KnnOptions{}).indices);
}

TEST(CleanPoints, FewDistinctPoints) {
  Pts p;
  for (int i = 0; i < 50; ++i) p.add({0.3, -1.25, 5.0});
  p.add({1, 1, 1});
  const CleanResult r = clean_points(p.view(), KnnOptions{}, {});
  EXPECT_EQ(r.duplicates, 49u);
  EXPECT_EQ(r.kept, (std::vector<index_t>{0, 50}));
  EXPECT_EQ(r.knn.k, 0u) << "no kNN for fewer than 3 points";
}

// Contaminated sphere shuffled: the same points are removed, whatever their positions.
TEST(CleanPoints, ShuffledInputRemovesTheSamePoints) {
  Pts s = sphere_sample(4000);
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(-1.2, 1.2);
  for (int i = 0; i < 80; ++i) s.add({u(rng), u(rng), u(rng)});
  for (int i = 0; i < 40; ++i) s.add(s.p(static_cast<std::size_t>(i) * 13));
  std::vector<index_t> perm(s.size());
  std::iota(perm.begin(), perm.end(), index_t{0});
  std::shuffle(perm.begin(), perm.end(), rng);
  Pts t;
  for (index_t i : perm) t.add(s.p(i));
  const CleanResult a = clean_points(s.view(), KnnOptions{}, {}), b = clean_points(t.view(), KnnOptions{}, {});
  EXPECT_EQ(a.duplicates, b.duplicates);
  EXPECT_EQ(a.outliers, b.outliers);
  EXPECT_GT(a.outliers, 40u);
  std::size_t differ = 0;
  for (std::size_t i = 0; i < t.size(); ++i) {
    // Exact twins are interchangeable: compare "this position is kept" rather than the index.
    differ += (a.role[perm[i]] == PointRole::outlier) != (b.role[i] == PointRole::outlier);
  }
  EXPECT_EQ(differ, 0u);
}

TEST(CleanPoints, BitIdenticalFor1And2And8Threads) {
  Pts s = sphere_sample(5000);
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> u(-1.2, 1.2);
  for (int i = 0; i < 200; ++i) s.add({u(rng), u(rng), u(rng)});
  for (int i = 0; i < 300; ++i) s.add(s.p(static_cast<std::size_t>(i) * 7));
  for (int i = 0; i < 300; ++i) {
    const Vec3 q = s.p(static_cast<std::size_t>(i) * 11 + 1);
    s.add({std::nextafter(q[0], 3.0), q[1], q[2]});
  }
  auto run = [&](int threads) {
    tbb::task_arena arena(threads);
    return arena.execute([&] { return clean_points(s.view(), KnnOptions{}, {}); });
  };
  const CleanResult ref = run(1);
  EXPECT_GT(ref.duplicates, 500u);
  EXPECT_GT(ref.outliers, 100u);
  for (int threads : {2, 8}) {
    const CleanResult r = run(threads);
    EXPECT_EQ(r.role, ref.role) << threads;
    EXPECT_EQ(r.kept, ref.kept) << threads;
    EXPECT_EQ(r.knn.indices, ref.knn.indices) << threads;
    EXPECT_EQ(r.diagnostics.isolated, ref.diagnostics.isolated) << threads;
    EXPECT_EQ(r.diagnostics.off_surface, ref.diagnostics.off_surface) << threads;
  }
}

}  // namespace
