// Samplers of the analytic surfaces with ground truth, and the sampling-radius estimator (contract
// in surface_sample.hpp). Determinism: every random quantity comes from a per-index stream
// Rng(hash64(seed', index)), parallel loops write by index, and reductions are sequential in index
// order; dart throwing is sequential in candidate order. Complexity: uniform O(n log n) (spacing's
// kd-tree); blue/adaptive O(K n) per radius-tuning pass (a few passes); sampling radius
// O(density * n log n).
#include "lfsrecon/sample/surface_sample.hpp"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>

#include "lfsrecon/core/error.hpp"
#include "sample_detail.hpp"

namespace lfsrecon {
using namespace detail::sample;

namespace {

// Stream tags so that different uses of one user seed never share random numbers.
constexpr std::uint64_t kTagSurface = 0x1111, kTagCandidate = 0x2222, kTagThin = 0x3333, kTagNoise = 0x4444,
                        kTagOutlier = 0x5555;
std::uint64_t stream(std::uint64_t seed, std::uint64_t tag) { return hash64(seed, tag); }

struct SurfPoint {
  Eigen::Vector3d x, n;
};

SurfPoint uniform_point(const ShapeParams& p, std::uint64_t seed, std::uint64_t i) {
  Rng rng(hash64(seed, i));
  double u = 0, v = 0;
  sample_uv(p, rng, u, v);
  const Chart ch = chart(p, u, v);
  return {ch.x, ch.n};
}

std::vector<double> flatten(const std::vector<SurfPoint>& v) {
  std::vector<double> out(3 * v.size());
  for (std::size_t i = 0; i < v.size(); ++i)
    for (int d = 0; d < 3; ++d) out[3 * i + d] = v[i].x[d];
  return out;
}

// ------------------------------------------------------------------ Poisson-disk dart throwing
// Accepted points are bucketed by radius level l (r in [r_min 2^l, r_min 2^(l+1))) into a hash
// grid per level whose cell is twice the level's largest radius R_l (r_min 2^(l+1), or r_max if
// smaller). A candidate x conflicts with y iff |x y| < min(r_x, r_y) <= reach = min(r_x, R_l), so
// only the cells that meet the cube of half-side reach around x can hold a conflict: 1 or 2 per
// axis, 3.4 on average instead of 27. Key and chain head share a slot, and the accepted points are
// copied beside the grid, so that a probe costs one cache miss, not three.
class LevelGrid {
 public:
  LevelGrid(double cell, std::size_t expected) : cell_(cell) {
    std::size_t cap = 64;
    while (cap < 2 * expected + 16) cap *= 2;
    slots_.assign(cap, Slot{});
  }
  void insert(const Eigen::Vector3d& x, std::int32_t id, std::vector<std::int32_t>& next) {
    const std::uint64_t k = key(cell_index(x.x()), cell_index(x.y()), cell_index(x.z()));
    std::size_t h = slot(k);
    while (slots_[h].key != kEmpty && slots_[h].key != k) h = (h + 1) & (slots_.size() - 1);
    slots_[h].key = k;
    next[static_cast<std::size_t>(id)] = slots_[h].head;
    slots_[h].head = id;
    if (++count_ * 2 > slots_.size()) grow();
  }
  [[nodiscard]] double radius() const { return 0.5 * cell_; }
  template <class F>
  bool any(const Eigen::Vector3d& x, double reach, const std::vector<std::int32_t>& next, F&& conflict) const {
    std::int64_t lo[3], hi[3];
    for (int d = 0; d < 3; ++d) {
      lo[d] = cell_index(x[d] - reach);
      hi[d] = cell_index(x[d] + reach);
    }
    for (std::int64_t cx = lo[0]; cx <= hi[0]; ++cx)
      for (std::int64_t cy = lo[1]; cy <= hi[1]; ++cy)
        for (std::int64_t cz = lo[2]; cz <= hi[2]; ++cz) {
          const std::uint64_t k = key(cx, cy, cz);
          std::size_t h = slot(k);
          while (slots_[h].key != kEmpty) {
            if (slots_[h].key == k) {
              for (std::int32_t id = slots_[h].head; id >= 0; id = next[static_cast<std::size_t>(id)])
                if (conflict(id)) return true;
              break;
            }
            h = (h + 1) & (slots_.size() - 1);
          }
        }
    return false;
  }

 private:
  static constexpr std::uint64_t kEmpty = ~0ULL;
  struct Slot {
    std::uint64_t key = kEmpty;
    std::int32_t head = -1;
  };
  [[nodiscard]] std::int64_t cell_index(double v) const { return static_cast<std::int64_t>(std::floor(v / cell_)); }
  [[nodiscard]] static std::uint64_t key(std::int64_t cx, std::int64_t cy, std::int64_t cz) {
    auto c = [](std::int64_t v) { return static_cast<std::uint64_t>(v + (1LL << 20)) & 0x1fffffULL; };
    return c(cx) | (c(cy) << 21) | (c(cz) << 42);
  }
  [[nodiscard]] std::size_t slot(std::uint64_t k) const {
    std::uint64_t s = k;
    return static_cast<std::size_t>(splitmix64(s)) & (slots_.size() - 1);
  }
  void grow() {
    std::vector<Slot> old = std::move(slots_);
    slots_.assign(old.size() * 2, Slot{});
    for (const Slot& o : old) {
      if (o.key == kEmpty) continue;
      std::size_t h = slot(o.key);
      while (slots_[h].key != kEmpty) h = (h + 1) & (slots_.size() - 1);
      slots_[h] = o;
    }
  }
  double cell_;
  std::vector<Slot> slots_;
  std::size_t count_ = 0;
};

// The levels of LevelGrid for radii k * base with base in [bmin, bmax], and the accepted points.
class DartGrids {
 public:
  struct Point {
    Eigen::Vector3d x;
    double base;
  };
  DartGrids(double bmin, double bmax, double k, std::size_t expected) : bmin_(bmin) {
    levels_ = std::max(1, std::min(12, static_cast<int>(std::floor(std::log2(bmax / bmin))) + 1));
    for (int l = 0; l < levels_; ++l)
      grids_.emplace_back(2 * k * bmin * (l + 1 == levels_ ? bmax / bmin : std::min(std::ldexp(1.0, l + 1), bmax / bmin)),
                          expected / static_cast<std::size_t>(levels_) + 16);
    pts_.reserve(expected);
  }
  void insert(const Eigen::Vector3d& x, double base, std::int32_t id) {
    int l = levels_ == 1 ? 0 : static_cast<int>(std::floor(std::log2(base / bmin_)));
    l = std::clamp(l, 0, levels_ - 1);
    const auto i = static_cast<std::size_t>(id);
    if (i >= next_.size()) {
      next_.resize(i + 1, -1);
      pts_.resize(i + 1);
    }
    pts_[i] = {x, base};
    grids_[static_cast<std::size_t>(l)].insert(x, id, next_);
  }
  [[nodiscard]] const Point& point(std::int32_t id) const { return pts_[static_cast<std::size_t>(id)]; }
  /// True when conflict(id) holds for an accepted point near x: every point closer to x than the
  /// smaller of `radius` and its own radius is visited.
  template <class F>
  bool any(const Eigen::Vector3d& x, double radius, F&& conflict) const {
    for (const LevelGrid& g : grids_)
      if (g.any(x, std::min(radius, g.radius()), next_, conflict)) return true;
    return false;
  }

 private:
  double bmin_;
  int levels_ = 1;
  std::vector<LevelGrid> grids_;
  std::vector<std::int32_t> next_;
  std::vector<Point> pts_;
};

// Accepts candidates in order; radius of candidate i is k * base[i]. Stops after `stop_after`
// acceptances. Returns accepted candidate indices in acceptance order.
std::vector<std::uint32_t> dart_throw(const std::vector<SurfPoint>& cand, const std::vector<double>& base, double k,
                                      std::size_t stop_after) {
  DartGrids grids(*std::min_element(base.begin(), base.end()), *std::max_element(base.begin(), base.end()), k,
                  stop_after);
  std::vector<std::uint32_t> acc;
  acc.reserve(stop_after + 1);
  for (std::uint32_t i = 0; i < cand.size() && acc.size() < stop_after; ++i) {
    const Eigen::Vector3d& x = cand[i].x;
    const double rx = k * base[i];
    const bool bad = grids.any(x, rx, [&](std::int32_t id) {
      const DartGrids::Point& y = grids.point(id);
      const double r = std::min(rx, k * y.base);
      return (y.x - x).squaredNorm() < r * r;
    });
    if (bad) continue;
    grids.insert(x, base[i], static_cast<std::int32_t>(acc.size()));
    acc.push_back(i);
  }
  return acc;
}

// Tunes k so that dart throwing accepts at least n candidates (count ~ 1/k^2), keeps the first n.
std::vector<std::uint32_t> poisson_n(const std::vector<SurfPoint>& cand, const std::vector<double>& base, double k0,
                                     std::size_t n, double& k_out) {
  double k = k0;
  for (int pass = 0; pass < 40; ++pass) {
    auto acc = dart_throw(cand, base, k, n + n / 50 + 1);
    if (acc.size() >= n) {
      acc.resize(n);
      k_out = k;
      return acc;
    }
    const double ratio = static_cast<double>(std::max<std::size_t>(acc.size(), 1)) / (1.01 * static_cast<double>(n));
    k *= std::clamp(std::sqrt(ratio), 0.5, 0.995);
  }
  throw Error(ErrorCode::invalid_argument, "sample_surface: Poisson-disk sampling could not reach n points (raise blue_candidates)");
}

// A maximal Poisson-disk sample of a surface with boundary covers the boundary curves too, but
// random darts rarely land in the thin strip between the sample's front and the rim: before this
// pass a point of the rim lay 1.34 spacings from the nearest sample (blue 20k disk, seed 2, while
// r is 0.91 spacings), and no mesh on the samples reaches past its front. So the rim gets darts of
// its own: 32 per radius along each loop, thrown in loop order after the random ones, each kept
// when no sample lies within the radius. Exactly n samples are kept by cutting the random darts at
// m with h(m) = m + fill(m) = n, found by bisection on h(lo) < n <= h(hi) (h(0) = fill(0) is a 1D
// sample of the rims, h(n) >= n). One more random dart changes fill by a few at most, so h(m) = n
// is found after the bisection's O(log n) fills or a short scan below it; where it is not, the
// last rim darts are dropped and leave their gaps open. Complexity O(n + rim darts * log n).
struct Darts {
  std::vector<SurfPoint> pts;
  std::vector<double> base;
};

Darts cover_boundary(const ShapeParams& p, const std::vector<SurfPoint>& cand, const std::vector<double>& base,
                     const std::vector<std::uint32_t>& acc, double k, const LfsTruth* truth) {
  const std::size_t n = acc.size();
  const double bmin = *std::min_element(base.begin(), base.end());
  Darts rim;
  for (const BoundaryLoop& l : boundary_loops(p)) {
    auto at = [&](double t) { return chart(p, l.u_b, l.v0 + (l.v1 - l.v0) * t); };
    double len = 0;
    for (int j = 0; j < 1024; ++j) len += (at((j + 1) / 1024.0).x - at(j / 1024.0).x).norm();
    const double want = std::ceil(32 * len / (k * bmin));
    const auto count = static_cast<std::size_t>(std::min(want, 64.0 * static_cast<double>(n) + 64));
    for (std::size_t j = 0; j < count; ++j) {
      const Chart ch = at((static_cast<double>(j) + 0.5) / static_cast<double>(count));
      rim.pts.push_back({ch.x, ch.n});
      rim.base.push_back(truth != nullptr ? (*truth)(ch.x) : 1.0);
    }
  }
  const double bmax = std::max(*std::max_element(base.begin(), base.end()),
                               *std::max_element(rim.base.begin(), rim.base.end()));
  const double lo_base = std::min(bmin, *std::min_element(rim.base.begin(), rim.base.end()));
  auto conflict = [k](const SurfPoint& a, double ba, const SurfPoint& b, double bb) {
    const double r = k * std::min(ba, bb);
    return (a.x - b.x).squaredNorm() < r * r;
  };
  // first[b]: the first random dart (acceptance index) that covers rim dart b, n if none
  std::vector<std::uint32_t> first(rim.pts.size(), static_cast<std::uint32_t>(n));
  {
    DartGrids grid(lo_base, bmax, k, n);
    for (std::size_t j = 0; j < n; ++j) grid.insert(cand[acc[j]].x, base[acc[j]], static_cast<std::int32_t>(j));
    for (std::size_t b = 0; b < rim.pts.size(); ++b)
      grid.any(rim.pts[b].x, k * rim.base[b], [&](std::int32_t id) {
        const auto j = static_cast<std::size_t>(id);
        if (j < first[b] && conflict(rim.pts[b], rim.base[b], cand[acc[j]], base[acc[j]]))
          first[b] = static_cast<std::uint32_t>(j);
        return false;
      });
  }
  auto fill = [&](std::size_t m) {
    std::vector<std::uint32_t> kept;
    DartGrids grid(lo_base, bmax, k, 64);
    for (std::size_t b = 0; b < rim.pts.size(); ++b) {
      if (first[b] < m) continue;
      if (grid.any(rim.pts[b].x, k * rim.base[b], [&](std::int32_t id) {
            const std::uint32_t c = kept[static_cast<std::size_t>(id)];
            return conflict(rim.pts[b], rim.base[b], rim.pts[c], rim.base[c]);
          }))
        continue;
      grid.insert(rim.pts[b].x, rim.base[b], static_cast<std::int32_t>(kept.size()));
      kept.push_back(static_cast<std::uint32_t>(b));
    }
    return kept;
  };
  std::size_t lo = 0, hi = n;
  std::vector<std::uint32_t> best = fill(0);
  if (best.size() < n) {
    best = fill(n);
    while (hi - lo > 1) {
      const std::size_t mid = lo + (hi - lo) / 2;
      auto f = fill(mid);
      if (mid + f.size() < n) {
        lo = mid;
      } else {
        hi = mid;
        best = std::move(f);
      }
    }
    for (std::size_t m = hi; m-- > 0 && hi - m <= 64 && hi + best.size() != n;) {
      auto f = fill(m);
      if (m + f.size() == n) {
        hi = m;
        best = std::move(f);
      }
    }
  } else {
    hi = 0;
  }
  Darts out;
  for (std::size_t j = 0; j < hi; ++j) {
    out.pts.push_back(cand[acc[j]]);
    out.base.push_back(base[acc[j]]);
  }
  for (std::size_t i = 0; i < best.size() && out.pts.size() < n; ++i) {
    out.pts.push_back(rim.pts[best[i]]);
    out.base.push_back(rim.base[best[i]]);
  }
  return out;
}

}  // namespace

double mean_spacing(const PointView& pts) {
  const std::size_t n = pts.size();
  if (n < 2) return 0;
  std::vector<double> xyz(3 * n);
  for (std::size_t i = 0; i < n; ++i)
    for (int d = 0; d < 3; ++d) xyz[3 * i + d] = pts.coord(i, d);
  const KdTree tree(std::move(xyz));
  std::vector<double> nn(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 2048), [&](const auto& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const KBest<2> b = tree.nearest<2>(pts.point(i));
      nn[i] = std::sqrt(b.id[0] == i ? b.d[1] : b.d[0]);
    }
  });
  double s = 0;
  for (double v : nn) s += v;
  return s / static_cast<double>(n);
}

// ------------------------------------------------------------------ sampling radius
namespace {

struct DenseLayout {
  std::size_t interior = 0;
  std::vector<BoundaryLoop> loops;
  std::vector<std::size_t> loop_count, loop_start;
  std::size_t total = 0;
};

bool owned_by(const KdTree& st, std::size_t s, const Eigen::Vector3d& sx, const Eigen::Vector3d& x) {
  const KBest<1> nn = st.nearest<1>(x);
  return nn.id[0] == s || nn.d[0] >= (x - sx).squaredNorm() * (1 - 1e-12);
}

// Newton from chart(u, v) to the point equidistant from s, t1 and t2 on the surface:
// g_k(u, v) = |X - s|^2 - |X - t_k|^2 = 2 X.(t_k - s) + |s|^2 - |t_k|^2 = 0. Accepted only if it is a
// vertex of s's restricted Voronoi cell (no sample strictly closer) within `reach` of `near`.
bool solve_vertex(const ShapeParams& p, const KdTree& st, const Eigen::Vector3d& sx, const Eigen::Vector3d& t1,
                  const Eigen::Vector3d& t2, double u, double v, const Eigen::Vector3d& near, double reach, double& r_out) {
  double u0 = 0, u1 = 0;
  u_range(p, u0, u1);
  const bool periodic = u_periodic(p.shape);
  const double c1 = sx.squaredNorm() - t1.squaredNorm(), c2 = sx.squaredNorm() - t2.squaredNorm();
  const Eigen::Vector3d d1 = t1 - sx, d2 = t2 - sx;
  bool converged = false;
  for (int it = 0; it < 40; ++it) {
    const Chart ch = chart(p, u, v);
    const double g1 = 2 * ch.x.dot(d1) + c1, g2 = 2 * ch.x.dot(d2) + c2;
    const double a = 2 * d1.dot(ch.xu), b = 2 * d1.dot(ch.xv), c = 2 * d2.dot(ch.xu), d = 2 * d2.dot(ch.xv);
    const double det = a * d - b * c;
    const double scale = (std::abs(a) + std::abs(b)) * (std::abs(c) + std::abs(d));
    if (!(scale > 0) || !(std::abs(det) > 1e-12 * scale)) return false;
    const double du = (d * g1 - b * g2) / det, dv = (a * g2 - c * g1) / det;
    u -= du;
    v -= dv;
    if (!periodic && (u < u0 || u > u1)) return false;
    if (std::abs(du) + std::abs(dv) < 1e-15 * (1 + std::abs(u) + std::abs(v))) { converged = true; break; }
  }
  (void)converged;
  const Eigen::Vector3d x = chart(p, u, v).x;
  const double ds = (x - sx).norm();
  if (std::abs(ds - (x - t1).norm()) > 1e-9 * (ds + 1e-300) || std::abs(ds - (x - t2).norm()) > 1e-9 * (ds + 1e-300)) return false;
  if ((x - near).norm() > reach) return false;
  const KBest<1> nn = st.nearest<1>(x);
  if (nn.d[0] < ds * ds * (1 - 1e-9)) return false;  // another sample is strictly closer: not s's vertex
  r_out = ds;
  return true;
}

// The furthest dense point chart(u, v) of s's cell lies near a cell vertex: solve for the vertex
// of s and the two nearest other samples of that point.
bool refine_vertex(const ShapeParams& p, const KdTree& st, std::size_t s, const Eigen::Vector3d& sx, double u, double v,
                   double reach, double& r_out) {
  const Eigen::Vector3d x0 = chart(p, u, v).x;
  const KBest<4> nb = st.nearest<4>(x0);
  Eigen::Vector3d t[2];
  int nt = 0;
  for (int k = 0; k < nb.count && nt < 2; ++k)
    if (nb.id[k] != s) t[nt++] = st.point(nb.id[k]);
  if (nt < 2) return false;
  return solve_vertex(p, st, sx, t[0], t[1], u, v, x0, reach, r_out);
}

// Vertices of s with pairs of its kNeigh nearest samples, Newton started at s itself: finds the
// cell vertices the dense estimate's furthest point does not lie next to (sliver corners). A pair
// is skipped when another neighbour lies well inside the circumsphere-in-plane of the triangle
// (s, ti, tj), which on a smooth surface at sample scale means the triple is not a cell vertex.
constexpr int kMaxCand = 128;
template <int K>
double all_vertices(const ShapeParams& p, const KdTree& st, std::size_t s, const Eigen::Vector3d& sx, double reach,
                    const index_t* adj, std::size_t nadj, double& kth) {
  // candidates: the samples seen as second-nearest by dense points of s's cell (its restricted
  // Delaunay neighbours, apart from ones sharing only a short edge) plus the K nearest samples
  const KBest<K + 1> nb = st.nearest<K + 1>(sx);
  kth = std::sqrt(nb.d[nb.count - 1]);
  std::array<index_t, kMaxCand> ids{};
  int nt = 0;
  for (std::size_t k = 0; k < nadj && nt < kMaxCand; ++k) ids[nt++] = adj[k];
  for (int k = 0; k < nb.count && nt < kMaxCand; ++k)
    if (nb.id[k] != s && std::find(ids.begin(), ids.begin() + nt, nb.id[k]) == ids.begin() + nt) ids[nt++] = nb.id[k];
  std::array<Eigen::Vector3d, kMaxCand> t;
  for (int k = 0; k < nt; ++k) t[k] = st.point(ids[k]);
  double u = 0, v = 0;
  bool have_uv = false;
  double best = 0;
  for (int i = 0; i < nt; ++i)
    for (int j = i + 1; j < nt; ++j) {
      const Eigen::Vector3d a = t[i] - sx, b = t[j] - sx, axb = a.cross(b);
      const double den = 2 * axb.squaredNorm();
      if (!(den > 1e-30 * a.squaredNorm() * b.squaredNorm())) continue;
      const Eigen::Vector3d c = sx + (a.squaredNorm() * b - b.squaredNorm() * a).cross(axb) / den;
      const double rc2 = (c - sx).squaredNorm();
      if (rc2 > reach * reach) continue;
      bool blocked = false;
      for (int k = 0; k < nt && !blocked; ++k)
        blocked = k != i && k != j && (c - t[k]).squaredNorm() < 0.5 * rc2;
      if (blocked) continue;
      if (!have_uv) {
        closest_uv(p, sx, u, v);
        have_uv = true;
      }
      double r = 0;
      if (solve_vertex(p, st, sx, t[i], t[j], u, v, sx, reach, r)) {
        best = std::max(best, r);
      } else {  // far vertex on a curved surface: start from the projected circumcentre instead
        double uc = 0, vc = 0;
        closest_uv(p, c, uc, vc);
        if (solve_vertex(p, st, sx, t[i], t[j], uc, vc, sx, reach, r)) best = std::max(best, r);
      }
    }
  return best;
}

// Walks along the boundary loop from the owned point at parameter v while the distance to s grows,
// and bisects the ownership change: the end of s's boundary arc.
double refine_boundary(const ShapeParams& p, const KdTree& st, std::size_t s, const Eigen::Vector3d& sx, const BoundaryLoop& l,
                       double v, double h) {
  auto X = [&](double t) { return chart(p, l.u_b, t).x; };
  double best = (X(v) - sx).norm();
  for (int dir = -1; dir <= 1; dir += 2) {
    double vp = v, dp = best;
    for (int step = 0; step < 64; ++step) {
      const double vn = vp + dir * h;
      const Eigen::Vector3d xn = X(vn);
      if (owned_by(st, s, sx, xn)) {
        const double dn = (xn - sx).norm();
        if (dn <= dp) break;
        vp = vn;
        dp = dn;
        continue;
      }
      double lo = vp, hi = vn;
      for (int it = 0; it < 60; ++it) {
        const double mid = 0.5 * (lo + hi);
        if (mid == lo || mid == hi) break;
        if (owned_by(st, s, sx, X(mid))) lo = mid; else hi = mid;
      }
      dp = std::max(dp, (X(lo) - sx).norm());
      break;
    }
    best = std::max(best, dp);
  }
  return best;
}

}  // namespace

std::vector<double> sampling_radius(const ShapeParams& shape, const PointView& samples, const SamplingRadiusOptions& opt) {
  const ShapeParams p = normalized(shape);
  const std::size_t n = samples.size();
  if (n == 0) return {};
  if (opt.density < 1) throw Error(ErrorCode::invalid_argument, "sampling_radius: density must be >= 1");
  std::vector<double> xyz(3 * n);
  for (std::size_t i = 0; i < n; ++i)
    for (int d = 0; d < 3; ++d) xyz[3 * i + d] = samples.coord(i, d);
  const KdTree st(std::move(xyz));

  DenseLayout lay;
  lay.interior = static_cast<std::size_t>(opt.density) * n;
  const double area = surface_facts(p).area;
  const double delta = std::sqrt(area / static_cast<double>(lay.interior));
  lay.loops = boundary_loops(p);
  lay.total = lay.interior;
  for (const auto& l : lay.loops) {
    double len = 0;
    for (int j = 0; j < 1024; ++j)
      len += (chart(p, l.u_b, l.v0 + (l.v1 - l.v0) * (j + 1) / 1024).x - chart(p, l.u_b, l.v0 + (l.v1 - l.v0) * j / 1024).x).norm();
    const auto m = static_cast<std::size_t>(std::ceil(len / (0.25 * delta))) + 8;
    lay.loop_start.push_back(lay.total);
    lay.loop_count.push_back(m);
    lay.total += m;
  }
  if (lay.total >= 0xffffffffULL) throw Error(ErrorCode::resource, "sampling_radius: too many dense points (lower density)");

  auto boundary_param = [&](std::size_t id, std::size_t& loop, double& v) {
    loop = 0;
    while (loop + 1 < lay.loops.size() && id >= lay.loop_start[loop + 1]) ++loop;
    const auto& l = lay.loops[loop];
    const double j = static_cast<double>(id - lay.loop_start[loop]);
    v = l.v0 + (l.v1 - l.v0) * (j + 0.5) / static_cast<double>(lay.loop_count[loop]);
  };
  auto dense_uv = [&](std::size_t id, double& u, double& v) {
    Rng rng(hash64(opt.seed, id));
    sample_uv(p, rng, u, v);
  };

  // Keys: float distance bits (monotone for non-negative floats) above (id + 1); 0 = nothing.
  // (owner, second nearest) pairs from the dense points: the cell adjacency, sorted (deterministic)
  tbb::enumerable_thread_specific<std::vector<std::uint64_t>> pair_buf;
  std::vector<std::atomic<std::uint64_t>> best_in(n), best_bd(n);
  for (std::size_t i = 0; i < n; ++i) { best_in[i] = 0; best_bd[i] = 0; }
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, lay.total, 4096), [&](const auto& r) {
    for (std::size_t id = r.begin(); id != r.end(); ++id) {
      Eigen::Vector3d x;
      if (id < lay.interior) {
        double u = 0, v = 0;
        dense_uv(id, u, v);
        x = chart(p, u, v).x;
      } else {
        std::size_t loop = 0;
        double v = 0;
        boundary_param(id, loop, v);
        x = chart(p, lay.loops[loop].u_b, v).x;
      }
      const KBest<2> nn = st.nearest<2>(x);
      if (opt.refine && nn.count == 2) pair_buf.local().push_back((static_cast<std::uint64_t>(nn.id[0]) << 32) | nn.id[1]);
      const auto fd = static_cast<float>(std::sqrt(nn.d[0]));
      const std::uint64_t key = (static_cast<std::uint64_t>(std::bit_cast<std::uint32_t>(fd)) << 32) | (id + 1);
      auto& slot = id < lay.interior ? best_in[nn.id[0]] : best_bd[nn.id[0]];
      std::uint64_t cur = slot.load(std::memory_order_relaxed);
      while (key > cur && !slot.compare_exchange_weak(cur, key, std::memory_order_relaxed)) {
      }
    }
  });

  std::vector<std::uint64_t> pairs;
  for (auto& b : pair_buf) pairs.insert(pairs.end(), b.begin(), b.end());
  tbb::parallel_sort(pairs.begin(), pairs.end());
  pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
  std::vector<std::size_t> adj_start(n + 1, 0);
  std::vector<index_t> adj(pairs.size());
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    ++adj_start[(pairs[k] >> 32) + 1];
    adj[k] = static_cast<index_t>(pairs[k] & 0xffffffffULL);
  }
  for (std::size_t i = 0; i < n; ++i) adj_start[i + 1] += adj_start[i];
  std::vector<double> out(n, 0.0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 256), [&](const auto& r) {
    for (std::size_t s = r.begin(); s != r.end(); ++s) {
      const Eigen::Vector3d sx = st.point(s);
      double rad = 0;
      if (const std::uint64_t k = best_in[s].load(); k != 0) {
        const std::size_t id = (k & 0xffffffffULL) - 1;
        double u = 0, v = 0;
        dense_uv(id, u, v);
        rad = (chart(p, u, v).x - sx).norm();
        double rv = 0;
        if (opt.refine && refine_vertex(p, st, s, sx, u, v, 6 * delta, rv)) rad = std::max(rad, rv);
      }
      if (opt.refine) {
        const KBest<2> nb = st.nearest<2>(sx);
        const double nn = std::sqrt(nb.id[0] == s ? nb.d[1] : nb.d[0]);
        // a vertex at distance r is defined by samples within 2 r of s: widen the candidate set
        // when the 16 nearest do not reach that far
        const index_t* a = adj.data() + adj_start[s];
        const std::size_t na = adj_start[s + 1] - adj_start[s];
        double kth = 0;
        rad = std::max(rad, all_vertices<16>(p, st, s, sx, 4 * std::max(rad, nn), a, na, kth));
        // (margin 2.5 > 2: the current rad may still be below the true r)
        if (2.5 * rad > kth && st.size() > 17) rad = std::max(rad, all_vertices<48>(p, st, s, sx, 4 * std::max(rad, nn), a, na, kth));
        if (2.5 * rad > kth && st.size() > 49) rad = std::max(rad, all_vertices<96>(p, st, s, sx, 4 * std::max(rad, nn), a, na, kth));
      }
      if (const std::uint64_t k = best_bd[s].load(); k != 0) {
        const std::size_t id = (k & 0xffffffffULL) - 1;
        std::size_t loop = 0;
        double v = 0;
        boundary_param(id, loop, v);
        const auto& l = lay.loops[loop];
        rad = std::max(rad, (chart(p, l.u_b, v).x - sx).norm());
        if (opt.refine) rad = std::max(rad, refine_boundary(p, st, s, sx, l, v, (l.v1 - l.v0) / static_cast<double>(lay.loop_count[loop])));
      }
      if (rad == 0) {  // no dense point landed in a tiny cell: half the distance to the nearest other sample
        const KBest<2> nb = st.nearest<2>(sx);
        rad = 0.5 * std::sqrt(nb.id[0] == s ? nb.d[1] : nb.d[0]);
      }
      out[s] = rad;
    }
  });
  return out;
}

// ------------------------------------------------------------------ the sampler
SurfaceSample sample_surface(const ShapeParams& shape, const SampleOptions& opt) {
  if (opt.n < 2) throw Error(ErrorCode::invalid_argument, "sample_surface: n must be >= 2");
  if (!(opt.noise >= 0) || !(opt.outliers >= 0) || !std::isfinite(opt.noise) || !std::isfinite(opt.outliers))
    throw Error(ErrorCode::invalid_argument, "sample_surface: noise and outliers must be finite and >= 0");
  if (opt.blue_candidates < 2) throw Error(ErrorCode::invalid_argument, "sample_surface: blue_candidates must be >= 2");
  // Points are indexed with 32 bits downstream; a fraction like 1e9 would otherwise end in an
  // allocation failure ("out of memory") instead of naming the option.
  constexpr double kMaxPoints = 2147483648.0;  // 2^31, the CLI's limit on n
  if (static_cast<double>(opt.n) * (1.0 + opt.outliers) > kMaxPoints)
    throw Error(ErrorCode::invalid_argument, "sample_surface: n = " + std::to_string(opt.n) + " with outliers = " +
                                                 std::to_string(opt.outliers) + " x n exceeds 2^31 points");
  SurfaceSample res;
  res.shape = normalized(shape);
  const ShapeParams& p = res.shape;
  res.facts = surface_facts(p);
  const std::size_t n = opt.n;
  const LfsTruth truth(p, opt.lfs);

  std::vector<SurfPoint> pts;
  std::vector<double> lfs;
  if (opt.sampling == Sampling::uniform) {
    pts.resize(n);
    const std::uint64_t sd = stream(opt.seed, kTagSurface);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 2048), [&](const auto& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) pts[i] = uniform_point(p, sd, i);
    });
  } else {
    const std::size_t want = static_cast<std::size_t>(opt.blue_candidates) * n;
    const std::uint64_t sd = stream(opt.seed, kTagCandidate);
    std::vector<SurfPoint> cand;
    std::vector<double> base;
    if (opt.sampling == Sampling::blue) {
      cand.resize(want);
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, want, 2048), [&](const auto& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) cand[i] = uniform_point(p, sd, i);
      });
      base.assign(want, 1.0);
    } else {
      // candidates with density ~ 1/lfs^2: uniform candidates thinned with probability (lfs_min/lfs)^2;
      // lfs_min is taken over a first pool, the pool grows until `want` candidates survive.
      std::vector<SurfPoint> pool;
      std::vector<double> pool_lfs;
      const std::uint64_t st = stream(opt.seed, kTagThin);
      double lmin = inf;
      std::size_t made = 0, kept = 0;
      std::vector<std::uint8_t> keep;
      while (kept < want && made < 64 * want) {
        const std::size_t chunk = std::max<std::size_t>(want, made);
        pool.resize(made + chunk);
        pool_lfs.resize(made + chunk);
        tbb::parallel_for(tbb::blocked_range<std::size_t>(made, made + chunk, 2048), [&](const auto& r) {
          for (std::size_t i = r.begin(); i != r.end(); ++i) {
            pool[i] = uniform_point(p, sd, i);
            pool_lfs[i] = truth(pool[i].x);
          }
        });
        if (made == 0) lmin = *std::min_element(pool_lfs.begin(), pool_lfs.end());
        keep.resize(made + chunk);
        for (std::size_t i = made; i < made + chunk; ++i) {
          Rng rng(hash64(st, i));
          const double w = std::min(1.0, (lmin / pool_lfs[i]) * (lmin / pool_lfs[i]));
          keep[i] = rng.uniform() < w;
          kept += keep[i];
        }
        made += chunk;
      }
      for (std::size_t i = 0; i < made; ++i)
        if (keep[i]) {
          cand.push_back(pool[i]);
          base.push_back(pool_lfs[i]);
        }
    }
    // initial radius: saturated random sequential packing leaves ~1.44 r^2 of area per point
    double inv = 0;
    for (double b : base) inv += 1 / (b * b);
    inv *= res.facts.area / static_cast<double>(cand.size());
    const double k0 = std::sqrt(inv / (1.44 * static_cast<double>(n)));
    double k = k0;
    const auto acc = poisson_n(cand, base, k0, n, k);
    res.poisson_radius = k;
    pts.resize(n);
    lfs.resize(n);
    if (has_boundary(p.shape)) {
      Darts d = cover_boundary(p, cand, base, acc, k, opt.sampling == Sampling::adaptive ? &truth : nullptr);
      pts = std::move(d.pts);
      if (opt.sampling == Sampling::adaptive) lfs = std::move(d.base);
    } else {
      for (std::size_t i = 0; i < n; ++i) {
        pts[i] = cand[acc[i]];
        if (opt.sampling == Sampling::adaptive) lfs[i] = base[acc[i]];
      }
    }
  }

  // truth on the clean points
  if (lfs.empty()) {
    lfs.resize(n);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const auto& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) lfs[i] = truth(pts[i].x);
    });
  }
  const std::vector<double> clean = flatten(pts);
  const PointView clean_view(clean.data(), n);
  res.spacing = mean_spacing(clean_view);
  if (opt.compute_sampling_radius) {
    SamplingRadiusOptions so;
    so.density = opt.sampling_radius_density;
    so.seed = hash64(opt.seed, 0x7777);
    res.sampling_radius = sampling_radius(p, clean_view, so);
  }
  const std::size_t m = static_cast<std::size_t>(std::llround(opt.outliers * static_cast<double>(n)));
  const std::size_t total = n + m;
  res.cloud.xyz.resize(3 * total);
  res.cloud.normals.assign(3 * total, 0.0f);
  res.lfs.assign(total, std::numeric_limits<double>::quiet_NaN());
  res.near_boundary.assign(total, 0);
  res.outlier.assign(total, 0);
  if (opt.compute_sampling_radius) res.sampling_radius.resize(total, std::numeric_limits<double>::quiet_NaN());
  const double sigma = opt.noise * res.spacing;
  const std::uint64_t sn = stream(opt.seed, kTagNoise);
  const bool bd = has_boundary(p.shape);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const auto& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      Eigen::Vector3d x = pts[i].x;
      if (sigma > 0) {
        Rng rng(hash64(sn, i));
        x += sigma * rng.normal() * pts[i].n;
      }
      for (int d = 0; d < 3; ++d) {
        res.cloud.xyz[3 * i + d] = x[d];
        res.cloud.normals[3 * i + d] = static_cast<float>(pts[i].n[d]);
      }
      res.lfs[i] = lfs[i];
      res.near_boundary[i] = bd && boundary_distance_lower_bound(p, pts[i].x) < res.spacing &&
                             distance_to_boundary(p, pts[i].x) < res.spacing;
    }
  });
  if (m > 0) {
    Eigen::Vector3d lo, hi;
    bounding_box(p, lo, hi);
    const Eigen::Vector3d pad = 0.1 * (hi - lo).cwiseMax(Eigen::Vector3d::Constant(0.1 * (hi - lo).maxCoeff()));
    lo -= pad;
    hi += pad;
    const std::uint64_t so = stream(opt.seed, kTagOutlier);
    for (std::size_t j = 0; j < m; ++j) {
      Rng rng(hash64(so, j));
      for (int d = 0; d < 3; ++d) res.cloud.xyz[3 * (n + j) + d] = rng.uniform(lo[d], hi[d]);
      res.outlier[n + j] = 1;
    }
  }
  return res;
}

}  // namespace lfsrecon
