// Issue 7 §3: determinism and concurrency of reconstruct(). Bit-identical mesh, φ, normals and
// flags for 1, 2, 3 and 8 threads (tbb::task_arena) and across repeated runs; the same mesh up to
// vertex relabelling for a shuffled input; two reconstructions running at the same time in one
// process agree with sequential runs; cancelling through the progress callback throws
// Error(cancelled) and leaves nothing behind that changes a rerun.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <cstring>
#include <exception>
#include <numeric>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <tbb/global_control.h>
#include <tbb/info.h>
#include <tbb/task_arena.h>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/mesh/reconstruct.hpp"
#include "lfsrecon/sample/surface_sample.hpp"

namespace {
using lfsrecon::index_t;

lfsrecon::PointCloud sample(lfsrecon::Shape shape, std::size_t n, std::uint64_t seed) {
  lfsrecon::SampleOptions o;
  o.n = n;
  o.sampling = lfsrecon::Sampling::blue;
  o.seed = seed;
  o.compute_sampling_radius = false;
  return lfsrecon::sample_surface({shape}, o).cloud;
}

// Three inputs that exercise different paths: closed, with boundary (H_s, boundary attachment),
// non-orientable (seam moves).
const lfsrecon::PointCloud& sphere() {
  static const lfsrecon::PointCloud c = sample(lfsrecon::Shape::sphere, 8000, 1);
  return c;
}
const lfsrecon::PointCloud& hemisphere() {
  static const lfsrecon::PointCloud c = sample(lfsrecon::Shape::hemisphere, 6000, 2);
  return c;
}
const lfsrecon::PointCloud& moebius() {
  static const lfsrecon::PointCloud c = sample(lfsrecon::Shape::moebius, 8000, 3);
  return c;
}

template <typename T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

void expect_identical(const lfsrecon::Reconstruction& a, const lfsrecon::Reconstruction& b) {
  EXPECT_GT(a.mesh.triangle_count(), 0u);
  EXPECT_TRUE(same_bytes(a.mesh.vertices, b.mesh.vertices));
  EXPECT_EQ(a.mesh.triangles, b.mesh.triangles);
  EXPECT_TRUE(same_bytes(a.phi, b.phi)) << "phi differs";
  EXPECT_TRUE(same_bytes(a.normals, b.normals)) << "normals differ";
  EXPECT_EQ(a.is_boundary, b.is_boundary);
  EXPECT_EQ(a.boundary_loops, b.boundary_loops);
  EXPECT_EQ(a.orientable, b.orientable);
  EXPECT_EQ(a.excluded, b.excluded);
  const auto &da = a.diagnostics, &db = b.diagnostics;
  EXPECT_EQ(da.unused, db.unused);
  EXPECT_EQ(da.degenerate, db.degenerate);
  EXPECT_EQ(da.sites, db.sites);
  EXPECT_EQ(da.site_triangles, db.site_triangles);
  EXPECT_EQ(da.graph.edges, db.graph.edges);
  EXPECT_EQ(da.lfs.boundary, db.lfs.boundary);
  EXPECT_EQ(da.adjacency.certified_pairs, db.adjacency.certified_pairs);
  EXPECT_EQ(da.faces.holes_filled, db.faces.holes_filled);
  EXPECT_EQ(da.reinsert.inserted, db.reinsert.inserted);
  EXPECT_EQ(da.reinsert.flips, db.reinsert.flips);
  ASSERT_EQ(a.stages.size(), b.stages.size());
  for (std::size_t i = 0; i < a.stages.size(); ++i) EXPECT_EQ(a.stages[i].name, b.stages[i].name);
}

// An arena of `threads` threads. Above the core count an arena alone gets only cores - 1 workers
// (the "8 threads" runs here were 2 on the 2-core machine until 2026-12-22), so a scoped
// global_control lets them in.
lfsrecon::Reconstruction in_arena(int threads, const lfsrecon::PointCloud& c, const lfsrecon::ReconstructOptions& o = {}) {
  std::optional<tbb::global_control> allow;
  if (threads > tbb::info::default_concurrency())
    allow.emplace(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
  tbb::task_arena arena(threads);
  return arena.execute([&] { return lfsrecon::reconstruct(c.view(), o); });
}

class ThreadCounts : public ::testing::TestWithParam<int> {};

const lfsrecon::PointCloud& input_for(int which) {
  return which == 0 ? sphere() : which == 1 ? hemisphere() : moebius();
}

TEST_P(ThreadCounts, BitIdenticalFor1238Threads) {
  const lfsrecon::PointCloud& c = input_for(GetParam());
  const lfsrecon::Reconstruction ref = in_arena(1, c);
  for (int threads : {2, 3, 8}) {
    SCOPED_TRACE(threads);
    expect_identical(ref, in_arena(threads, c));
  }
}

// The stages on the input's own order (ReconstructOptions::reorder_spatially off): every tie-break
// must still be schedule-free.
TEST_P(ThreadCounts, BitIdenticalFor1And3ThreadsWithoutTheSpatialOrder) {
  const lfsrecon::PointCloud& c = input_for(GetParam());
  lfsrecon::ReconstructOptions o;
  o.reorder_spatially = false;
  expect_identical(in_arena(1, c, o), in_arena(3, c, o));
}

// The region-parallel reinsertion (blocks of 1000 points here, so 5-7 blocks and both parallel
// rounds; by default it starts at 65 536 points to insert, which no test input reaches): the same
// bytes for 1, 2 and 3 threads - and, in the ThreadSanitizer run of CI, its blocks' writes into the
// shared mesh are checked for races (no other test there takes this path).
TEST_P(ThreadCounts, RegionParallelReinsertionBitIdenticalFor1And2And3Threads) {
  const lfsrecon::PointCloud& c = input_for(GetParam());
  lfsrecon::ReconstructOptions o;
  o.reinsert.region_points = 1000;
  const lfsrecon::Reconstruction ref = in_arena(1, c, o);
  EXPECT_GE(ref.diagnostics.reinsert.regions, 5u);
  EXPECT_GT(ref.diagnostics.reinsert.deferred, 0u);
  for (int threads : {2, 3}) {
    SCOPED_TRACE(threads);
    expect_identical(ref, in_arena(threads, c, o));
  }
}

TEST_P(ThreadCounts, BitIdenticalAcrossRepeatedRuns) {
  const lfsrecon::PointCloud& c = input_for(GetParam());
  const lfsrecon::Reconstruction ref = in_arena(2, c);
  for (int rep = 0; rep < 3; ++rep) {
    SCOPED_TRACE(rep);
    expect_identical(ref, in_arena(2, c));
  }
}

INSTANTIATE_TEST_SUITE_P(Determinism, ThreadCounts, ::testing::Values(0, 1, 2), [](const auto& param_info) {
  return std::string(param_info.param == 0 ? "Sphere" : param_info.param == 1 ? "Hemisphere" : "Moebius");
});

class Shuffle : public ::testing::TestWithParam<int> {};

// The cloud with its points in a seeded random order: shuffled point i is original point perm[i].
std::pair<std::vector<index_t>, lfsrecon::PointCloud> shuffled(const lfsrecon::PointCloud& c, int which) {
  const std::size_t n = c.size();
  std::vector<index_t> perm(n);
  std::iota(perm.begin(), perm.end(), index_t{0});
  std::mt19937_64 rng(42 + static_cast<unsigned>(which));
  std::shuffle(perm.begin(), perm.end(), rng);
  lfsrecon::PointCloud s;
  s.xyz.resize(3 * n);
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t d = 0; d < 3; ++d) s.xyz[3 * i + d] = c.xyz[3 * perm[i] + d];
  return {std::move(perm), std::move(s)};
}

// Shuffled input: the shuffled point i is the original point perm[i]. Triangles mapped back through
// perm must form the same set; φ, normals and flags must follow their points; every stage's counts
// must agree (the first that differs names the stage that depends on the input order).
// With reorder_spatially (the default) both runs work on the same spatially sorted copy, so this
// holds by construction up to exact duplicates; `reorder` false tests the stages' own
// coordinate-derived tie-breaks on the input's order.
void expect_same_mesh_shuffled(const lfsrecon::PointCloud& c, int which, bool reorder = true) {
  const std::size_t n = c.size();
  const auto [perm, s] = shuffled(c, which);
  lfsrecon::ReconstructOptions o;
  o.reorder_spatially = reorder;
  const lfsrecon::Reconstruction a = in_arena(2, c, o), b = in_arena(2, s, o);
  auto canonical = [](std::vector<std::array<index_t, 3>> t) {
    for (auto& x : t) std::sort(x.begin(), x.end());
    std::sort(t.begin(), t.end());
    return t;
  };
  std::vector<std::array<index_t, 3>> ta, tb;
  for (std::size_t t = 0; t < a.mesh.triangle_count(); ++t)
    ta.push_back({a.mesh.triangles[3 * t], a.mesh.triangles[3 * t + 1], a.mesh.triangles[3 * t + 2]});
  for (std::size_t t = 0; t < b.mesh.triangle_count(); ++t)
    tb.push_back({perm[b.mesh.triangles[3 * t]], perm[b.mesh.triangles[3 * t + 1]], perm[b.mesh.triangles[3 * t + 2]]});
  ASSERT_GT(ta.size(), 0u);
  EXPECT_EQ(ta.size(), tb.size());
  const auto ca = canonical(ta), cb = canonical(tb);
  std::vector<std::array<index_t, 3>> only_a, only_b;
  std::set_difference(ca.begin(), ca.end(), cb.begin(), cb.end(), std::back_inserter(only_a));
  std::set_difference(cb.begin(), cb.end(), ca.begin(), ca.end(), std::back_inserter(only_b));
  EXPECT_TRUE(only_a.empty() && only_b.empty())
      << only_a.size() << " triangles only in the original order's mesh, " << only_b.size() << " only in the shuffled one's";
  std::size_t phi_diff = 0, flag_diff = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double pa = a.phi[perm[i]], pb = b.phi[i];
    phi_diff += std::memcmp(&pa, &pb, sizeof pa) != 0;
    flag_diff += a.is_boundary[perm[i]] != b.is_boundary[i];
  }
  EXPECT_EQ(phi_diff, 0u);
  EXPECT_EQ(flag_diff, 0u);
  const auto &da = a.diagnostics, &db = b.diagnostics;
  EXPECT_EQ(da.graph.edges, db.graph.edges);
  EXPECT_EQ(da.sites, db.sites);
  EXPECT_EQ(da.voronoi.max_hop, db.voronoi.max_hop);
  EXPECT_EQ(da.voronoi.max_region_size, db.voronoi.max_region_size);
  EXPECT_EQ(da.adjacency.witness_edges, db.adjacency.witness_edges);
  EXPECT_EQ(da.adjacency.certified_pairs, db.adjacency.certified_pairs);
  EXPECT_EQ(da.faces.consensus_triangles, db.faces.consensus_triangles);
  EXPECT_EQ(da.faces.holes_filled, db.faces.holes_filled);
  EXPECT_EQ(da.faces.pinch_triangles_removed, db.faces.pinch_triangles_removed);
  EXPECT_EQ(da.site_triangles, db.site_triangles);
  EXPECT_EQ(da.reinsert.inserted, db.reinsert.inserted);
  EXPECT_EQ(da.reinsert.boundary_attachments, db.reinsert.boundary_attachments);
  EXPECT_EQ(da.reinsert.attach_refusals, db.reinsert.attach_refusals);
  // (Flip counts are not compared: the order of insertions may change the flips on the way to
  // the same final mesh - the sphere takes 24215 against 24568.)
  EXPECT_EQ(a.boundary_loops.size(), b.boundary_loops.size());
  EXPECT_EQ(a.orientable, b.orientable);
  EXPECT_EQ(a.diagnostics.unused, b.diagnostics.unused);
}

TEST_P(Shuffle, ShuffledInputGivesTheSameMesh) { expect_same_mesh_shuffled(input_for(GetParam()), GetParam()); }
TEST_P(Shuffle, ShuffledInputGivesTheSameMeshWithoutTheSpatialOrder) {
  expect_same_mesh_shuffled(input_for(GetParam()), GetParam(), false);
}

// Noisy random samples: area-uniform 6000-point hemispheres, seeds 1-4, normal noise 0, 0.5 and 1
// spacing. (Found by this session's reviewer, measured 2026-12-18 18:12: at 0.5 spacing seeds 1
// and 3 failed - seed 1: 11763 vs 11752 triangles, 590 / 566 only in one of the meshes, boundary
// attachments 23 vs 45 - while every earlier stage agreed after relabelling. The faces stage may
// orient a component of the site mesh either way depending on the input order, and the
// reinsertion kept that winding, so its insertions started from a mirrored mesh and rounded
// differently; it now orients the site mesh from its own key order.) The blue-noise fixtures
// above never showed it.
TEST(ShuffleNoisySample, ShuffledNoisyHemisphereGivesTheSameMesh) {
  for (std::uint64_t seed = 1; seed <= 4; ++seed)
    for (const double noise : {0.0, 0.5, 1.0}) {
      SCOPED_TRACE("seed " + std::to_string(seed) + " noise " + std::to_string(noise));
      lfsrecon::SampleOptions o;
      o.n = 6000;
      o.sampling = lfsrecon::Sampling::uniform;
      o.seed = seed;
      o.noise = noise;
      o.compute_sampling_radius = false;
      const lfsrecon::PointCloud c = lfsrecon::sample_surface({lfsrecon::Shape::hemisphere}, o).cloud;
      expect_same_mesh_shuffled(c, 1);
      expect_same_mesh_shuffled(c, 1, false);
    }
}

// Orientation too: the same oriented triangles (up to rotation of each triple), or every triangle
// of a component reversed (a consistent choice of the other side).
TEST_P(Shuffle, ShuffledInputGivesTheSameOrientation) {
  const lfsrecon::PointCloud& c = input_for(GetParam());
  if (GetParam() == 2) GTEST_SKIP() << "the Moebius strip has no orientation";
  const auto [perm, s] = shuffled(c, GetParam());
  const lfsrecon::Reconstruction a = in_arena(2, c), b = in_arena(2, s);
  auto rotated = [](std::array<index_t, 3> x) {
    std::rotate(x.begin(), std::min_element(x.begin(), x.end()), x.end());
    return x;
  };
  std::vector<std::array<index_t, 3>> ta, tb, tb_flipped;
  for (std::size_t t = 0; t < a.mesh.triangle_count(); ++t)
    ta.push_back(rotated({a.mesh.triangles[3 * t], a.mesh.triangles[3 * t + 1], a.mesh.triangles[3 * t + 2]}));
  for (std::size_t t = 0; t < b.mesh.triangle_count(); ++t) {
    const index_t x = perm[b.mesh.triangles[3 * t]], y = perm[b.mesh.triangles[3 * t + 1]], z = perm[b.mesh.triangles[3 * t + 2]];
    tb.push_back(rotated({x, y, z}));
    tb_flipped.push_back(rotated({x, z, y}));
  }
  std::sort(ta.begin(), ta.end());
  std::sort(tb.begin(), tb.end());
  std::sort(tb_flipped.begin(), tb_flipped.end());
  EXPECT_TRUE(ta == tb || ta == tb_flipped) << "the shuffled input's mesh is oriented differently";
}

std::string shape_label(int which) { return which == 0 ? "Sphere" : which == 1 ? "Hemisphere" : "Moebius"; }

// (Failed while reinsertion ordered by input index: 14 / 215 / 273 triangles differed on the
// sphere / hemisphere / Möbius strip; passes since the reinsertion orders and orients from
// coordinate keys.)
INSTANTIATE_TEST_SUITE_P(Determinism, Shuffle, ::testing::Values(0, 1, 2),
                         [](const auto& param_info) { return shape_label(param_info.param); });

// Two reconstructions at the same time, each in its own std::thread (and the library's TBB work
// of both sharing the pool), against the same runs one after the other.
TEST(Determinism, ConcurrentReconstructionsMatchSequential) {
  const lfsrecon::Reconstruction seq_a = lfsrecon::reconstruct(hemisphere().view());
  const lfsrecon::Reconstruction seq_b = lfsrecon::reconstruct(moebius().view());
  lfsrecon::Reconstruction par_a, par_b, par_a2;
  std::exception_ptr ea, eb, ec;
  std::thread ta([&] {
    try {
      par_a = lfsrecon::reconstruct(hemisphere().view());
    } catch (...) {
      ea = std::current_exception();
    }
  });
  std::thread tb([&] {
    try {
      par_b = lfsrecon::reconstruct(moebius().view());
    } catch (...) {
      eb = std::current_exception();
    }
  });
  std::thread tc([&] {  // the same input as thread a, concurrently
    try {
      par_a2 = in_arena(1, hemisphere());
    } catch (...) {
      ec = std::current_exception();
    }
  });
  ta.join();
  tb.join();
  tc.join();
  ASSERT_FALSE(ea || eb || ec);
  expect_identical(seq_a, par_a);
  expect_identical(seq_b, par_b);
  expect_identical(seq_a, par_a2);
}

// ---------------------------------------------------------------------------------------------
// Progress and cancellation

struct ProgressLog {
  std::vector<std::string> stages;
  std::vector<double> fractions;
  std::thread::id caller = std::this_thread::get_id();
  bool wrong_thread = false;
};

TEST(Determinism, ProgressIsMonotoneFromTheCallingThreadAndChangesNothing) {
  ProgressLog log;
  lfsrecon::ReconstructOptions o;
  o.progress = [&](std::string_view stage, double f) {
    log.stages.emplace_back(stage);
    log.fractions.push_back(f);
    log.wrong_thread |= std::this_thread::get_id() != log.caller;
    return true;
  };
  const lfsrecon::Reconstruction with = in_arena(2, hemisphere(), o);
  const lfsrecon::Reconstruction without = in_arena(2, hemisphere());
  expect_identical(without, with);
  EXPECT_FALSE(log.wrong_thread);
  ASSERT_FALSE(log.fractions.empty());
  EXPECT_TRUE(std::is_sorted(log.fractions.begin(), log.fractions.end()));
  EXPECT_GE(log.fractions.front(), 0.0);
  EXPECT_EQ(log.fractions.back(), 1.0);
  for (const char* s : {"knn", "lfs", "graph", "subsample", "voronoi", "adjacency", "faces", "reinsert"})
    EXPECT_NE(std::find(log.stages.begin(), log.stages.end(), s), log.stages.end()) << "no progress report for " << s;
}

class CancelAt : public ::testing::TestWithParam<const char*> {};

// Cancel on the first report of the given stage: Error(cancelled) naming it, and later stages never
// reported; then a rerun in the same process gives the identical result.
TEST_P(CancelAt, ThrowsCancelledAndARerunIsIdentical) {
  const std::string target = GetParam();
  const lfsrecon::Reconstruction ref = in_arena(2, hemisphere());
  std::vector<std::string> seen;
  lfsrecon::ReconstructOptions o;
  o.progress = [&](std::string_view stage, double) {
    seen.emplace_back(stage);
    return stage != target;
  };
  try {
    (void)in_arena(2, hemisphere(), o);
    FAIL() << "not cancelled at " << target;
  } catch (const lfsrecon::Error& e) {
    EXPECT_EQ(e.code(), lfsrecon::ErrorCode::cancelled);
    EXPECT_NE(std::string(e.what()).find(target), std::string::npos) << e.what();
  }
  ASSERT_FALSE(seen.empty());
  EXPECT_EQ(seen.back(), target) << "progress reported after the callback returned false";
  expect_identical(ref, in_arena(2, hemisphere()));
  // The same options object, now allowing everything, also reproduces the result.
  o.progress = [](std::string_view, double) { return true; };
  expect_identical(ref, in_arena(2, hemisphere(), o));
}

INSTANTIATE_TEST_SUITE_P(Determinism, CancelAt,
                         ::testing::Values("knn", "lfs", "graph", "subsample", "voronoi", "adjacency", "faces", "reinsert", "done"));

// Cancelling one of two concurrent reconstructions leaves the other untouched.
TEST(Determinism, CancellingOneOfTwoConcurrentRuns) {
  const lfsrecon::Reconstruction ref = lfsrecon::reconstruct(moebius().view());
  lfsrecon::Reconstruction other;
  std::atomic<bool> cancelled{false};
  std::thread t1([&] {
    lfsrecon::ReconstructOptions o;
    o.progress = [](std::string_view stage, double) { return stage != "faces"; };
    try {
      (void)lfsrecon::reconstruct(hemisphere().view(), o);
    } catch (const lfsrecon::Error& e) {
      cancelled = e.code() == lfsrecon::ErrorCode::cancelled;
    }
  });
  std::exception_ptr e2;
  std::thread t2([&] {
    try {
      other = lfsrecon::reconstruct(moebius().view());
    } catch (...) {
      e2 = std::current_exception();
    }
  });
  t1.join();
  t2.join();
  ASSERT_FALSE(e2);
  EXPECT_TRUE(cancelled);
  expect_identical(ref, other);
}

}  // namespace
