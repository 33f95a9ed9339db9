// Merging of coincident points and detection of outliers; see clean/clean_points.hpp for the
// contract. Complexity and thread-safety are stated there.
//
// Why these criteria:
//  * Exact duplicates are found by hashing the coordinates' bit patterns, not by kNN: ten copies
//    of a point would fill most of a k = 16 row with ties at distance 0, and the row would no
//    longer describe the neighbourhood (that is what made every φ degenerate).
//  * "Near" is relative to the local spacing (the k-th neighbour distance d_k): a point within
//    1e-6 d_k of another adds no information the surface could be resolved with, while every
//    stage that builds cells, triangles or normals from the pair meets a difference vector 1e6
//    times shorter than the rest - a zero-area triangle in all but name. Relative to d_k, not to
//    a global length, because density varying 1000:1 is legal. The second bound, a few ulps of
//    the coordinates' magnitude, covers data far from the origin (1e7 offset, 1 mm spacing: one
//    ulp is 1.9e-6 spacings), where the difference of two such points has no correct digit in
//    direction and so cannot take part in any geometric decision.
//  * Outliers: two independent signs, each sufficient.
//    Isolated: the k-th-neighbour distance r(p) exceeds `isolation_ratio` times the smallest r
//    within `hops` kNN hops. On a sample of a surface r varies slowly: it is ~ sqrt(k / (π ρ)) with
//    a density ρ that may vary by 1000:1 across the surface but by little over a few spacings;
//    boundary points have r larger by about sqrt(2), random (Poisson) sampling adds a factor ~1.5
//    between neighbours, so 3 leaves room for both. A volumetric outlier's r is about its distance
//    to whatever is nearest, and within a few hops its rows reach the (much denser) surface. The
//    minimum over hops, rather than the neighbours' median, is what catches outliers whose
//    neighbours are mostly other outliers. A candidate of the minimum test whose neighbours'
//    median r is not as far below its own must also fail a sheet test (its neighbourhood is not a
//    thin plane through it), since real scans have density steps the minimum test alone takes
//    for outliers (bunny00: 550 false positives without it, 0 with it; recall unchanged).
//    Off-surface: the point's distance e to the PCA plane of its k neighbours (itself left out;
//    trimmed of up to k/4 neighbours beyond 3 RMS of the plane, so that other outliers among them
//    neither tilt nor thicken it) exceeds `residual_sigmas` times their RMS distance t to that
//    plane plus `residual_spacing` times r(p). On a smooth surface e is the sag of the curvature (e^2 ~ 3 t^2) or the noise
//    (e ~ t for Gaussian noise, so 4 t is a 4-sigma bound before the r term); at a crease or where
//    two sheets meet, t itself is large. An outlier one spacing above a clean surface has e ~ r/2
//    and t ~ 0. The r term keeps collinear and exactly planar inputs (t = 0, e = rounding) in.
//    Only points whose neighbours' centroid c lies farther than residual_spacing x r from them are
//    judged (e <= |c| for the untrimmed plane): that skips the eigen solves in every surface's
//    interior, where the neighbours surround the point.
//    Neighbours' vote (the off-surface criterion seen from the other side): a point a few
//    spacings off a surface has, as its k nearest, a small patch of the surface right below it
//    plus any outlier near it, and one or two of those outweigh the patch in the covariance: its
//    own plane turns to contain the normal and e ~ 0. The surface points of its row do not have it
//    in theirs, so their planes are the surface's. A point its own plane keeps but that lies off
//    the planes of more than vote_fraction (3/4) of its unflagged neighbours, by the same bound with
//    the larger of the two r (a sparse point next to a dense patch sees the patch's curvature over
//    its own r), is off-surface. At a boundary, a crease, a crossing or a thin plate the point lies
//    on the planes of its own side, which hold more than a quarter of its row (a near-crease plane
//    is thick and holds it anyway); 1/2 instead of 3/4 took 5-6 points of bunny00 and armadillo
//    lying by another sheet of the surface (6-7 of 16 votes on their own sheet), 3/4 none, with
//    the same recall. Only the points whose own plane was fitted are put to the vote: k fits each.
//    Beside a denser sheet (isolated): a point whose row lies to one side of it (neighbours'
//    centroid > r/2 away, as for the vote) and holds at most beside_fraction (1 of 16) members
//    that have it within their own k-th-neighbour distance. On a surface sample the kNN relation
//    is nearly symmetric (measured, k = 16: every point of the 50k blue-noise sphere, disk and
//    Möbius strip and of kitten is in the rows of >= 4 of its own row, of bunny00's all but one in
//    >= 2, that one in 1 with a two-sided row); a point a few spacings beside a denser
//    sheet, in its plane, sees only a patch of that sheet, whose points all have nearer neighbours
//    of their own - the sheet does not reach it at its own spacing, and nothing on its side is
//    nearer than the sheet. Neither of the other tests sees it: its r is < 3x the sheet's (2-3x at
//    4-8 spacings out) and it lies in the sheet's planes. At a real density step the sparse
//    side's border points have their own side in their rows, and those have them in theirs
//    (abrupt planar steps of 2x-10x in spacing between jittered grids: no flag added by this test;
//    bunny00's steps, 0 of 37706). The one lone
//    partner allowed is the other one of a pair of such points. One-sidedness alone would not do:
//    0.6-0.7 r flagged 2-23 of bunny00's points by its density steps; the reverse count alone
//    (<= 1) one. Only one-sided points are counted (O(k) each).
//  * Several rounds: once the outliers found are removed, the rows of the rest are recomputed and
//    both criteria applied again - outliers in a clump hide one another (each is "surface" to the
//    others' planes and spacing) until the clump is thinned.
// Measured (2026-12-13, defaults, k = 16; scratch driver over the fixtures of the tests):
//  false positives 0 on the nine test_reconstruct_shapes shapes at 20k blue noise, the sphere, disk
//  and Möbius strip at 50k area-uniform and 20k adaptive, Gaussian noise 0.1 / 0.2 spacing at 50k,
//  and test_robustness's density 1000:1, noise 0.25 / 0.5, 90°, 30°, 10° and 5° creases, crossing
//  sheets, thin plate, two sheets 1-3 spacings apart, 1e7 offset and flat square; bunny00, kitten,
//  fandisk, armadillo, hippo1, blobby, hand 0 (camel 179, elephant 11, cow 10 - 8 isolated - of
//  those meshes' vertices, as many before the vote: their triangle sizes jump by more than 3x).
//  Largest isolation ratio on the fixtures 2.94 (uniform disk, boundary; blue noise <= 1.8).
//  Recall (before the vote -> with it; 23:25): sphere 8k + 1 / 5 / 10% outliers 75 -> 77 of 80,
//  355 -> 374 of 400, 693 -> 754 of 800, every one kept within 0.82 spacings of the sphere (before:
//  up to 7.1); 50k + 1%: sphere 486 -> 492 of 500 (kept ones within 0.77 spacings), Möbius 492 of
//  500 (3 kept 3.6-5.5 spacings past the strip's boundary, in its plane), disk 130 of 500 (the
//  disk's bounding box is flat: its outliers lie in its plane, and those outside the disk form a
//  sparse planar sample joining it, a density step). What is left is noise-like (< 1 spacing) or
//  planar.
//  The beside-a-sheet test (2026-12-20, same driver, k = 16): Möbius 50k + 1% 492 -> 495 of 500,
//  none left in the mesh past the boundary (the 3 at 3.6-5.5 spacings now caught); disk 130 -> 151
//  (left in the mesh: 68 outliers 27-90 spacings out, a planar Poisson sample of the padding at its
//  own scale, and 10 at 1.5-3.2 spacings, boundary points to every local measure); sphere 492 of
//  500 as before; false positives still 0 on the sphere, disk and Möbius samples, bunny00 and kitten.
//  Gaussian noise along the normal on the 50k sphere removes more of the shell's outer fringe:
//  sigma 0.1-0.5 spacings 0 -> 0 (0.5: 1 off-surface both), 1: 8 -> 20, 1.5: 12 -> 86, 2: 12 -> 108,
//  every one more than 2.7 (1) and 1.78 (1.5, 2) sigma, i.e. 2.7-3.6 spacings, off the sphere.
//  It is an option, off by default, because of what it does on real scans (libcgal-demo's
//  points_3, the CLI with beside_fraction 1/16 against off, 2026-12-20): points removed radar.xyz
//  95 -> 128, building.ply 430 -> 446, poste_france.xyz 20 -> 25, sphere_20k.xyz 23 -> 92, the
//  others (bunny00, kitten, 26 more files) unchanged; of the points it took out of the mesh most lie
//  on the surface - distance to the nearest vertex still in the mesh, in mean edge lengths: radar
//  median 2.0 (0.0-9.1), building 2.2 (0.8-7.5), poste_france 0.8 (0.6-3.2) - and radar's mesh
//  gained a boundary loop (1 -> 2). Losing real points on scans weighs more than catching outliers
//  a synthetic fixture draws in the surface's plane.
#include "lfsrecon/clean/clean_points.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cstddef>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include "lfsrecon/core/error.hpp"
#include "../core/in_range.hpp"
#include "../core/working_scale.hpp"

namespace lfsrecon {
namespace detail {
namespace {

constexpr std::size_t kGrain = 4096;
constexpr std::size_t kPrefetch = 16;

struct Key {
  std::uint64_t b[3];
  bool operator==(const Key&) const = default;
};

// -0 and +0 are the same position; x + 0.0 maps -0 to +0 and leaves everything else alone.
inline Key key_of(const PointView& p, std::size_t i) {
  Key k;
  for (int d = 0; d < 3; ++d) k.b[d] = std::bit_cast<std::uint64_t>(p.coord(i, d) + 0.0);
  return k;
}

inline std::uint64_t mix(std::uint64_t x) {
  x ^= x >> 30;
  x *= 0xbf58476d1ce4e5b9ULL;
  x ^= x >> 27;
  x *= 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

inline std::uint64_t hash_of(const Key& k) {
  return mix(mix(mix(k.b[0] + 0x9e3779b97f4a7c15ULL) ^ k.b[1]) ^ std::rotl(k.b[2], 21));
}

// Lexicographic order of coordinates, the tie-break that does not depend on input positions.
inline bool coord_less(const PointView& p, index_t a, index_t b) {
  for (int d = 0; d < 3; ++d) {
    const double x = p.coord(a, d) + 0.0, y = p.coord(b, d) + 0.0;
    if (x != y) return x < y;
  }
  return a < b;  // equal coordinates: only after exact merging was skipped
}

index_t find_root(std::vector<index_t>& parent, index_t x) {
  while (parent[x] != x) {
    parent[x] = parent[parent[x]];
    x = parent[x];
  }
  return x;
}

// Last finite squared distance of row i (rows are padded with +inf only when k >= n).
inline double kth_dist2(const KnnResult& knn, std::size_t i) {
  const std::span<const double> d = knn.distances2(i);
  for (std::size_t j = d.size(); j-- > 0;)
    if (std::isfinite(d[j])) return d[j];
  return 0.0;
}

constexpr std::size_t kMaxRow = 128;
// The vote is put only to points whose neighbours' centroid lies farther than this x r from them:
// one a few spacings off a surface has its row to one side (recall on the fixtures is the same as
// with 0.25), a boundary point ~0.42 r; the interior points of an area-uniform (Poisson) sample pass
// the 0.25 r of the own-plane test by the thousand and made the vote 6x the cost of the rest.
constexpr double kVoteOffset = 0.5;  // rows longer than this (k > 128) use their first 128 entries
// The beside-a-sheet test needs rows long enough for "(almost) none of them" to mean something: with
// a handful of neighbours, zero reverse ones can happen by chance at a boundary (not measured; the
// default k is 16, and k < 8 leaves the test out).
constexpr std::size_t kBesideMinRow = 8;

struct Plane {
  Eigen::Vector3d centre, normal;
  double thickness;  // RMS distance of the points used to the plane
};

Plane fit_plane(const std::array<Eigen::Vector3d, kMaxRow>& q, const std::array<bool, kMaxRow>& use, std::size_t cnt) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  double w = 0;
  for (std::size_t a = 0; a < cnt; ++a)
    if (use[a]) {
      c += q[a];
      cov.noalias() += q[a] * q[a].transpose();
      w += 1;
    }
  c /= w;
  cov = cov / w - c * c.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
  es.computeDirect(cov);
  return {c, es.eigenvectors().col(0), std::sqrt(std::max(es.eigenvalues()[0], 0.0))};
}

}  // namespace
}  // namespace detail

DuplicateClasses exact_duplicates(const PointView& points) {
  using namespace detail;
  DuplicateClasses out;
  const std::size_t n = points.size();
  if (n < 2) return out;
  if (n > (std::size_t{1} << 31)) throw Error(ErrorCode::invalid_argument, "exact_duplicates: more than 2^31 points");
  // Open addressing, load <= 1/2. A slot holds a 32-bit fingerprint of the hash (high half, so
  // that probing past other classes rarely touches their coordinates) and the smallest index of
  // its class (low half): the first arrival claims the slot, later members lower the index with a
  // CAS loop, so the final table does not depend on the order of arrival even though which slot
  // a class occupies may. Indices are < 2^31, so no entry equals the empty marker.
  constexpr std::uint64_t kEmpty = ~std::uint64_t{0};
  const std::size_t capacity = std::bit_ceil(2 * n);
  const std::size_t mask = capacity - 1;
  std::vector<std::uint64_t> table(capacity, kEmpty);
  auto index_of = [](std::uint64_t e) { return static_cast<index_t>(e & 0xffffffffULL); };
  std::atomic<bool> any{false};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, kGrain), [&](const tbb::blocked_range<std::size_t>& r) {
    bool local = false;
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      // The slot is a cache miss per point on clean input: ask for a later point's in advance.
      if (i + kPrefetch < r.end()) __builtin_prefetch(&table[hash_of(key_of(points, i + kPrefetch)) & mask]);
      const Key k = key_of(points, i);
      const std::uint64_t h = hash_of(k), fp = h & 0xffffffff00000000ULL;
      const std::uint64_t mine = fp | i;
      for (std::size_t s = h & mask;; s = (s + 1) & mask) {
        std::atomic_ref<std::uint64_t> slot(table[s]);
        std::uint64_t cur = slot.load(std::memory_order_relaxed);
        if (cur == kEmpty) {
          if (slot.compare_exchange_strong(cur, mine, std::memory_order_relaxed)) break;
          // Lost the race: `cur` now holds the winner, examined below.
        }
        if ((cur & 0xffffffff00000000ULL) == fp && key_of(points, index_of(cur)) == k) {
          local = true;
          while (i < index_of(cur) && !slot.compare_exchange_weak(cur, mine, std::memory_order_relaxed)) {
          }
          break;
        }
      }
    }
    if (local) any.store(true, std::memory_order_relaxed);
  });
  if (!any.load()) return out;
  out.representative.resize(n);
  out.duplicates = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, kGrain), std::size_t{0},
      [&](const tbb::blocked_range<std::size_t>& r, std::size_t count) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          const Key k = key_of(points, i);
          const std::uint64_t h = hash_of(k), fp = h & 0xffffffff00000000ULL;
          for (std::size_t s = h & mask;; s = (s + 1) & mask) {
            const std::uint64_t cur = table[s];  // read-only now
            if ((cur & 0xffffffff00000000ULL) == fp && key_of(points, index_of(cur)) == k) {
              out.representative[i] = index_of(cur);
              count += index_of(cur) != i;
              break;
            }
          }
        }
        return count;
      },
      [](std::size_t a, std::size_t b) { return a + b; });
  return out;
}

DuplicateClasses near_duplicates(const PointView& points, const KnnResult& knn, const DuplicateOptions& options) {
  using namespace detail;
  DuplicateClasses out;
  const std::size_t n = points.size();
  if (n < 2 || knn.k == 0) return out;
  if (knn.size() != n)
    throw Error(ErrorCode::invalid_argument, "near_duplicates: " + std::to_string(knn.size()) + " kNN rows for " +
                                                 std::to_string(n) + " points");
  const double eps = std::numeric_limits<double>::epsilon();
  auto tolerance2 = [&](std::size_t i) {
    double m = 0;
    for (int d = 0; d < 3; ++d) m = std::max(m, std::abs(points.coord(i, d)));
    // A point ~1e200 from the rest has an overflowed k-th distance and a tolerance whose square
    // overflows: inf <= inf would make every neighbour its duplicate. The relative part is then
    // dropped and the square capped (an overflowed distance is never near).
    const double kth2 = kth_dist2(knn, i);
    const double rel = std::isfinite(kth2) ? options.relative_tolerance * std::sqrt(kth2) : 0.0;
    const double t = std::max(rel, options.ulp_tolerance * eps * m);
    return std::min(t * t, std::numeric_limits<double>::max());
  };
  // Candidates: the nearest neighbour is near. Flags, then a sequential gather, so that the list
  // is in index order whatever the thread count.
  std::vector<std::uint8_t> candidate(n, 0);
  const std::size_t count = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, kGrain), std::size_t{0},
      [&](const tbb::blocked_range<std::size_t>& r, std::size_t c) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          const bool near = knn.distances2(i)[0] <= tolerance2(i);
          candidate[i] = near;
          c += near;
        }
        return c;
      },
      [](std::size_t a, std::size_t b) { return a + b; });
  if (count == 0) return out;

  std::vector<index_t> parent(n);
  for (std::size_t i = 0; i < n; ++i) parent[i] = static_cast<index_t>(i);
  std::vector<index_t> touched;
  for (std::size_t i = 0; i < n; ++i) {
    if (!candidate[i]) continue;
    const double t2 = tolerance2(i);
    const std::span<const index_t> row = knn.neighbours(i);
    const std::span<const double> d2 = knn.distances2(i);
    touched.push_back(static_cast<index_t>(i));
    for (std::size_t j = 0; j < row.size() && d2[j] <= t2; ++j) {
      if (row[j] == invalid_index) break;
      touched.push_back(row[j]);
      const index_t a = find_root(parent, static_cast<index_t>(i)), b = find_root(parent, row[j]);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  }
  std::sort(touched.begin(), touched.end());
  touched.erase(std::unique(touched.begin(), touched.end()), touched.end());
  // best[root] = the class member with the smallest coordinates; `candidate` is reused as the
  // "best[root] is set" mark.
  std::fill(candidate.begin(), candidate.end(), 0);
  std::vector<index_t> best(n, invalid_index);
  for (index_t t : touched) {
    const index_t r = find_root(parent, t);
    if (!candidate[r] || coord_less(points, t, best[r])) best[r] = t;
    candidate[r] = 1;
  }
  out.representative.resize(n);
  for (std::size_t i = 0; i < n; ++i) out.representative[i] = static_cast<index_t>(i);
  for (index_t t : touched) {
    out.representative[t] = best[find_root(parent, t)];
    out.duplicates += out.representative[t] != t;
  }
  return out;
}

std::vector<OutlierKind> find_outliers(const PointView& points, const KnnResult& knn, const OutlierOptions& options) {
  using namespace detail;
  const std::size_t n = points.size();
  std::vector<OutlierKind> kind(n, OutlierKind::none);
  const std::size_t k = knn.k;
  if (n < 4 || k < 3) return kind;  // no plane and no spacing to compare with
  if (knn.size() != n)
    throw Error(ErrorCode::invalid_argument, "find_outliers: " + std::to_string(knn.size()) + " kNN rows for " +
                                                 std::to_string(n) + " points");
  // r(p), then its minimum over `hops` hops (ping-pong between two arrays).
  std::vector<double> r(n), m(n), m2(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, kGrain), [&](const tbb::blocked_range<std::size_t>& b) {
    for (std::size_t i = b.begin(); i != b.end(); ++i) r[i] = std::sqrt(kth_dist2(knn, i));
  });
  m = r;
  for (unsigned h = 0; h < options.hops; ++h) {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, kGrain), [&](const tbb::blocked_range<std::size_t>& b) {
      for (std::size_t i = b.begin(); i != b.end(); ++i) {
        double v = m[i];
        for (index_t j : knn.neighbours(i))
          if (j != invalid_index) v = std::min(v, m[j]);
        m2[i] = v;
      }
    });
    m.swap(m2);
  }
  std::vector<double>().swap(m2);
  // The trimmed PCA plane of p's neighbours (p itself left out), in coordinates relative to p
  // (offsets of 1e7 would cancel digits). False when the row is too short.
  auto fit_at = [&](std::size_t i, Plane& pl) {
    const Eigen::Vector3d p = points.point(i);
    std::array<Eigen::Vector3d, kMaxRow> q;
    std::size_t cnt = 0;
    for (index_t j : knn.neighbours(i)) {
      if (j == invalid_index || cnt == kMaxRow) break;
      q[cnt++] = points.point(j) - p;
    }
    if (cnt < 3) return false;
    std::array<bool, kMaxRow> use;
    use.fill(true);
    pl = fit_plane(q, use, cnt);
    // Trimmed refit: while the farthest neighbour lies beyond 3 RMS of the plane, it is taken
    // for another outlier (they tilt and thicken the plane) and dropped, at most a quarter of
    // the row - so that at a crease or a crossing the minority sheet cannot be trimmed away.
    for (std::size_t dropped = 0; dropped < cnt / 4; ++dropped) {
      double worst = -1;
      std::size_t wa = 0;
      for (std::size_t a = 0; a < cnt; ++a) {
        const double d = use[a] ? std::abs(pl.normal.dot(q[a] - pl.centre)) : -1.0;
        if (d > worst) {
          worst = d;
          wa = a;
        }
      }
      if (worst <= 3 * pl.thickness + 0.01 * r[i]) break;
      use[wa] = false;
      pl = fit_plane(q, use, cnt);
    }
    return true;
  };
  // Distance e of p to that plane (p is the origin there) and the plane's RMS thickness.
  auto plane_test = [&](std::size_t i, double& e, double& thickness) {
    Plane pl;
    if (!fit_at(i, pl)) return false;
    e = std::abs(pl.normal.dot(pl.centre));
    thickness = pl.thickness;
    return true;
  };
  // voted[i]: p's own plane was fitted and did not flag it; the neighbours' planes vote below.
  std::vector<std::uint8_t> voted(n, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, kGrain), [&](const tbb::blocked_range<std::size_t>& b) {
    std::array<double, kMaxRow> nr;
    for (std::size_t i = b.begin(); i != b.end(); ++i) {
      double e = 0, thickness = 0;
      if (r[i] > options.isolation_ratio * m[i]) {
        // A candidate by the minimum over hops. It is isolated outright when its neighbours'
        // median r is as far below its own; else only when its neighbourhood is not a thin sheet
        // through it: on real scans the density steps (the bunny's filled bottom, its ears) put
        // hundreds of surface points past the minimum test (measured: 356-550 of bunny00's
        // 37706), all with e and thickness below 0.06 r, while outliers hidden in a clump see a
        // thick cloud and those alone by a surface lie off its plane.
        std::size_t cnt = 0;
        for (index_t j : knn.neighbours(i))
          if (j != invalid_index && cnt < kMaxRow) nr[cnt++] = r[j];
        std::nth_element(nr.begin(), nr.begin() + cnt / 2, nr.begin() + cnt);
        const bool far_from_median = cnt > 0 && r[i] > options.isolation_ratio * nr[cnt / 2];
        if (far_from_median || !plane_test(i, e, thickness) || e > options.sheet_tolerance * r[i] ||
            thickness > options.sheet_tolerance * r[i]) {
          kind[i] = OutlierKind::isolated;
          continue;
        }
      }
      // e = |n . c| <= |c|: where the neighbours' centroid is within the r term of p (the
      // interior of any surface), no plane can flag p and the eigen solve is skipped.
      Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
      std::size_t cnt = 0;
      for (index_t j : knn.neighbours(i))
        if (j != invalid_index && cnt < kMaxRow) centroid += points.point(j) - points.point(i), ++cnt;
      const double offset = cnt < 3 ? 0.0 : (centroid / static_cast<double>(cnt)).norm();
      // Beside a denser sheet: the row lies to one side of p and (almost) none of its members has
      // p within its own k-th-neighbour distance, i.e. p is a neighbour of none of its neighbours:
      // the sheet they sample does not reach p at their own spacing, and nothing on p's side is
      // nearer. Reverse neighbours are counted by distance (d(p, q) <= r(q)), ties counted in.
      if (cnt >= kBesideMinRow && offset > kVoteOffset * r[i] && options.beside_fraction >= 0) {
        const std::span<const double> d2 = knn.distances2(i);
        std::size_t reverse = 0, a = 0;
        for (index_t j : knn.neighbours(i)) {
          if (j == invalid_index || a == kMaxRow) break;
          reverse += d2[a++] <= kth_dist2(knn, j);
        }
        if (static_cast<double>(reverse) <= options.beside_fraction * static_cast<double>(cnt)) {
          kind[i] = OutlierKind::isolated;
          continue;
        }
      }
      if (!(r[i] > options.isolation_ratio * m[i])) {
        if (cnt < 3 || offset <= options.residual_spacing * r[i]) continue;
        if (!plane_test(i, e, thickness)) continue;
      }
      if (e > options.residual_sigmas * thickness + options.residual_spacing * r[i])
        kind[i] = OutlierKind::off_surface;
      else
        voted[i] = offset > kVoteOffset * r[i];
    }
  });
  if (options.vote_fraction >= 1) return kind;
  // Neighbours' votes. A point a few spacings above a surface sees, as its k nearest, a small
  // patch of the surface right below it plus whatever outliers are near: one or two of those
  // outweigh the patch in its covariance, and its own plane turns to contain the normal (e ~ 0).
  // The surface points among its neighbours do not see it (it is beyond their k-th neighbour), so
  // their own planes are the surface's, and it lies far off them. Hence: off the planes of more
  // than vote_fraction of its unflagged neighbours (same bound as above, with their thickness and
  // r) is off-surface. At a boundary, crease or crossing the point lies on its own side's planes,
  // which hold the majority of its row; a near-crease plane is thick and contains it anyway.
  std::vector<std::uint8_t> by_vote(n, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, kGrain), [&](const tbb::blocked_range<std::size_t>& b) {
    for (std::size_t i = b.begin(); i != b.end(); ++i) {
      if (!voted[i]) continue;
      const Eigen::Vector3d p = points.point(i);
      std::size_t votes = 0, off = 0;
      for (index_t j : knn.neighbours(i)) {
        if (j == invalid_index || kind[j] != OutlierKind::none) continue;
        Plane pl;
        if (!fit_at(j, pl)) continue;
        ++votes;
        const double e = std::abs(pl.normal.dot(p - points.point(j) - pl.centre));
        off += e > options.residual_sigmas * pl.thickness + options.residual_spacing * std::max(r[i], r[j]);
      }
      by_vote[i] = votes >= 3 && static_cast<double>(off) > options.vote_fraction * static_cast<double>(votes);
    }
  });
  for (std::size_t i = 0; i < n; ++i)
    if (by_vote[i]) kind[i] = OutlierKind::off_surface;
  return kind;
}

namespace {

CleanResult clean_points_impl(const PointView& points, const KnnOptions& knn_options, const CleanOptions& options,
                              bool check_scale) {
  if (const int e = check_scale ? detail::working_scale_exponent(points) : 0; e != 0) {
    // Squared distances would overflow (inf <= inf: every neighbour a duplicate) or underflow
    // (core/working_scale.hpp): the cleaning of an exactly scaled copy, its lengths scaled back.
    const std::vector<double> xyz = detail::scaled_copy(points, e);
    CleanResult r = clean_points_impl(PointView(xyz.data(), points.size()), knn_options, options, false);
    for (double& c : r.xyz) c = std::ldexp(c, e);
    for (double& d : r.knn.dist2) d = std::ldexp(d, 2 * e);
    return r;
  }
  CleanResult res;
  const std::size_t n = points.size();
  res.role.assign(n, PointRole::kept);

  auto knn_of = [&](const PointView& v) {
    KnnOptions o = knn_options;
    o.k = std::min<std::size_t>(o.k, v.size() - 1);
    ++res.diagnostics.knn_passes;
    // `points` itself is in range; a strict subset may have another robust extent: checked again.
    return v.size() == n ? detail::all_knn_in_range(v, o) : all_knn(v, o);
  };
  auto compact = [&](const std::vector<index_t>& idx, std::vector<double>& xyz) {
    xyz.resize(3 * idx.size());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, idx.size(), detail::kGrain), [&](const tbb::blocked_range<std::size_t>& b) {
      for (std::size_t j = b.begin(); j != b.end(); ++j)
        for (int d = 0; d < 3; ++d) xyz[3 * j + static_cast<std::size_t>(d)] = points.coord(idx[j], d);
    });
  };

  // 1. Exact duplicates, before any kNN. w1 = input indices of the class representatives.
  DuplicateClasses exact;
  if (options.duplicates.enabled) exact = exact_duplicates(points);
  res.diagnostics.exact_duplicates = exact.duplicates;
  std::vector<index_t> w1;
  std::vector<double> xyz1;
  if (exact.representative.empty()) {
    w1.resize(n);
    for (std::size_t i = 0; i < n; ++i) w1[i] = static_cast<index_t>(i);
  } else {
    w1.reserve(n - exact.duplicates);
    for (std::size_t i = 0; i < n; ++i)
      if (exact.representative[i] == i) w1.push_back(static_cast<index_t>(i));
    compact(w1, xyz1);
  }
  const PointView v1 = exact.representative.empty() ? points : PointView(xyz1.data(), w1.size());
  if (w1.size() < 3) {  // nothing to judge near or far by; the caller has too few points anyway
    for (std::size_t i = 0; i < n; ++i)
      if (!exact.representative.empty() && exact.representative[i] != i) res.role[i] = PointRole::duplicate;
    res.kept = std::move(w1);
    res.xyz = std::move(xyz1);
    res.duplicates = exact.duplicates;
    return res;
  }

  // 2. kNN of the distinct points; 3. near duplicates and outliers from it.
  KnnResult knn1 = knn_of(v1);
  DuplicateClasses near;
  if (options.duplicates.enabled) near = near_duplicates(v1, knn1, options.duplicates);
  res.diagnostics.near_duplicates = near.duplicates;
  std::vector<OutlierKind> kind;
  if (options.outliers.enabled) kind = find_outliers(v1, knn1, options.outliers);

  // Role of each distinct point (index into w1), then of every input point through its class;
  // class_rep[i] = input index of the kept representative of i's class (for later rounds).
  const std::size_t m = w1.size();
  std::vector<PointRole> role1(m, PointRole::kept);
  std::size_t removed = 0;
  for (std::size_t w = 0; w < m; ++w) {
    const index_t q = near.representative.empty() ? static_cast<index_t>(w) : near.representative[w];
    const OutlierKind kq = kind.empty() ? OutlierKind::none : kind[q];
    if (kq != OutlierKind::none) {
      role1[w] = PointRole::outlier;
      if (q == w) ++(kq == OutlierKind::isolated ? res.diagnostics.isolated : res.diagnostics.off_surface);
    } else if (q != w) {
      role1[w] = PointRole::duplicate;
    }
    removed += role1[w] != PointRole::kept;
  }
  const bool merged = !exact.representative.empty() || !near.representative.empty();
  std::vector<index_t> class_rep;
  if (exact.representative.empty()) {
    res.role = std::move(role1);
    if (merged) {
      class_rep.resize(n);
      for (std::size_t i = 0; i < n; ++i) class_rep[i] = near.representative[i];
    }
  } else {
    class_rep.resize(n);
    // Input index -> w1 position of its exact representative (w1 is ascending).
    for (std::size_t i = 0; i < n; ++i) {
      const index_t e = exact.representative[i];
      const std::size_t w = static_cast<std::size_t>(std::lower_bound(w1.begin(), w1.end(), e) - w1.begin());
      const PointRole r1 = role1[w];
      res.role[i] = e != i && r1 == PointRole::kept ? PointRole::duplicate : r1;
      class_rep[i] = w1[near.representative.empty() ? w : near.representative[w]];
    }
  }

  // Later rounds: removing outliers changes the rows of the rest (an outlier among outliers may
  // now see the surface, and the surface's planes are no longer tilted by them), so detect again
  // on the points left, until a round finds nothing or the rounds are used up.
  KnnResult knn = std::move(knn1);
  std::vector<index_t> cur = std::move(w1);
  std::vector<double> xyz = std::move(xyz1);
  for (unsigned round = 1; removed > 0; ++round) {
    removed = 0;
    cur.clear();
    for (std::size_t i = 0; i < n; ++i)
      if (res.role[i] == PointRole::kept) cur.push_back(static_cast<index_t>(i));
    knn = KnnResult{};
    compact(cur, xyz);
    if (cur.size() < 3) break;
    const PointView v(xyz.data(), cur.size());
    knn = knn_of(v);
    if (!options.outliers.enabled || round >= options.outliers.rounds) break;
    kind = find_outliers(v, knn, options.outliers);
    for (std::size_t w = 0; w < cur.size(); ++w)
      if (kind[w] != OutlierKind::none) {
        res.role[cur[w]] = PointRole::outlier;
        ++(kind[w] == OutlierKind::isolated ? res.diagnostics.isolated : res.diagnostics.off_surface);
        ++removed;
      }
    if (removed > 0 && merged)  // the duplicates of a new outlier are outliers too
      for (std::size_t i = 0; i < n; ++i)
        if (res.role[i] == PointRole::duplicate && res.role[class_rep[i]] == PointRole::outlier) res.role[i] = PointRole::outlier;
  }
  for (PointRole r : res.role) {
    res.duplicates += r == PointRole::duplicate;
    res.outliers += r == PointRole::outlier;
  }
  res.kept = std::move(cur);
  res.xyz = std::move(xyz);
  res.knn = std::move(knn);
  return res;
}

}  // namespace

CleanResult clean_points(const PointView& points, const KnnOptions& knn_options, const CleanOptions& options) {
  return clean_points_impl(points, knn_options, options, true);
}

CleanResult detail::clean_points_in_range(const PointView& points, const KnnOptions& knn_options,
                                          const CleanOptions& options) {
  return clean_points_impl(points, knn_options, options, false);
}

}  // namespace lfsrecon
