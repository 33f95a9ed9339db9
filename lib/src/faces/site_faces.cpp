// Step 6: umbrella consensus faces of the site mesh (see site_faces.hpp for the rule).
#include "lfsrecon/faces/site_faces.hpp"

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>
#include <tuple>
#include <unordered_map>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/lfs/restricted_voronoi_cell.hpp"

namespace lfsrecon {
namespace {

using Vec3 = Eigen::Vector3d;

inline std::uint64_t ekey(index_t a, index_t b) {
  return a < b ? (static_cast<std::uint64_t>(a) << 32) | b : (static_cast<std::uint64_t>(b) << 32) | a;
}

// Insert-only open-addressing table from 64-bit keys to a triangle id, for the mesh's edges and
// its sorted corner triples. Why not std::unordered_*: the repair rounds re-index the whole site
// mesh several times, and one heap node per entry made that indexing 60% of the stage (0.12 of
// 0.2 s at 1e6 points, 47k triangles). Linear probing at load <= 1/2; never iterated, so its
// layout cannot leak into the output.
class KeyTable {
 public:
  void clear_for(std::size_t expected) {
    std::size_t cap = 16;
    while (cap < 2 * expected) cap *= 2;
    keys_.assign(cap, kEmpty);
    values_.assign(cap, invalid_index);
    size_ = 0;
    has_empty_key_ = false;
    shift_ = 64;
    for (std::size_t c = cap; c > 1; c >>= 1) --shift_;
  }
  /// Inserts (key, value) unless the key is present (the first value stays, like emplace).
  void insert(std::uint64_t key, index_t value) {
    if (key == kEmpty) {
      if (!has_empty_key_) has_empty_key_ = true, empty_key_value_ = value;
      return;
    }
    if (2 * (size_ + 1) > keys_.size()) grow();
    std::size_t i = slot(key);
    while (keys_[i] != kEmpty) {
      if (keys_[i] == key) return;
      i = (i + 1) & (keys_.size() - 1);
    }
    keys_[i] = key;
    values_[i] = value;
    ++size_;
  }
  /// The value stored with key, or invalid_index when absent.
  [[nodiscard]] index_t find(std::uint64_t key) const noexcept {
    if (key == kEmpty) return has_empty_key_ ? empty_key_value_ : invalid_index;
    for (std::size_t i = slot(key);; i = (i + 1) & (keys_.size() - 1)) {
      if (keys_[i] == key) return values_[i];
      if (keys_[i] == kEmpty) return invalid_index;
    }
  }
  [[nodiscard]] bool contains(std::uint64_t key) const noexcept { return find(key) != invalid_index; }

 private:
  static constexpr std::uint64_t kEmpty = ~std::uint64_t{0};
  [[nodiscard]] std::size_t slot(std::uint64_t key) const noexcept {
    return static_cast<std::size_t>((key * 0x9E3779B97F4A7C15ULL) >> shift_);  // Fibonacci hashing
  }
  void grow() {
    std::vector<std::uint64_t> keys = std::move(keys_);
    std::vector<index_t> values = std::move(values_);
    const bool had = has_empty_key_;
    const index_t had_value = empty_key_value_;
    clear_for(keys.size());
    for (std::size_t i = 0; i < keys.size(); ++i)
      if (keys[i] != kEmpty) insert(keys[i], values[i]);
    if (had) insert(kEmpty, had_value);
  }
  std::vector<std::uint64_t> keys_;
  std::vector<index_t> values_;
  std::size_t size_ = 0;
  unsigned shift_ = 60;
  bool has_empty_key_ = false;
  index_t empty_key_value_ = invalid_index;
};

// Umbrella of every site, stored in the slots of the certified CSR (an umbrella never has more
// entries than the site has certified neighbours).
struct Umbrellas {
  std::vector<index_t> nb;          // site-local neighbour ids, CCW in the site's tangent plane
  std::vector<std::uint8_t> state;  // per wedge (nb[k], nb[k+1]): 0 open, 1 proposed, 2 kept
  std::vector<std::uint32_t> size;  // per site
};

struct CellScratch {
  RestrictedVoronoiCell cell;
  std::vector<std::pair<double, index_t>> order;  // (|d|^2, neighbour)
  std::vector<detail::HalfPlane> planes;
  std::vector<Vec3> offsets;
  std::vector<index_t> id_to_nb;
};

// Largest angle of a triangle in 3D (radians); +inf for a degenerate one.
double max_angle(const Vec3& a, const Vec3& b, const Vec3& c) {
  const double la = (b - c).squaredNorm(), lb = (a - c).squaredNorm(), lc = (a - b).squaredNorm();
  if (!(la > 0 && lb > 0 && lc > 0)) return std::numeric_limits<double>::infinity();
  // Largest angle is opposite the longest side: law of cosines.
  double l0 = la, l1 = lb, l2 = lc;
  if (l1 > l0) std::swap(l0, l1);
  if (l2 > l0) std::swap(l0, l2);
  const double cosv = (l1 + l2 - l0) / (2.0 * std::sqrt(l1 * l2));
  return std::acos(std::clamp(cosv, -1.0, 1.0));
}

// Whether a fill patch would cover an empty disk of more than `radius` local sample spacings. The
// sample points near the loop are those of the regions of its sites and of their certified
// neighbours; the spacing is their median distance to the 6th nearest of them, times sqrt(pi / 6)
// (the radius of a disk holding 6 points is sqrt(6 / (pi rho)), so this is 1 / sqrt(rho) for
// density rho); a disk is empty when a point of a grid on a patch triangle has none of those
// points within the radius in the triangle's plane (points farther off the plane than the
// triangle is long belong to another sheet and are skipped). In-plane distances, so that a coarse
// patch on a curved surface is not empty merely because its chords lie below the points. Cost:
// O(r log r + q r) for r points and q <= 128 spacing queries (a sweep along x, mostly far less),
// plus O(g) for g = 21 grid points per patch triangle where the patch is covered (each grid point
// first tries the point that covered the one before) and O(g r) once for a real hole.
bool covers_empty_disk(const std::vector<index_t>& loop, const std::vector<Triangle>& patch, const std::vector<Vec3>& pos,
                       const PointView& points, const SiteAdjacency& adjacency, double radius,
                       std::vector<index_t>& near, std::vector<Vec3>& rp) {
  const CsrGraph& g = adjacency.graph;
  near.assign(loop.begin(), loop.end());
  for (const index_t s : loop)
    for (const index_t q : g.neighbours_of(s)) near.push_back(q);
  std::sort(near.begin(), near.end());
  near.erase(std::unique(near.begin(), near.end()), near.end());
  rp.clear();
  for (const index_t s : near)
    for (std::size_t r = adjacency.region_offsets[s]; r < adjacency.region_offsets[s + 1]; ++r)
      rp.push_back(points.point(adjacency.region_points[r]));
  if (rp.size() < 8) return false;
  // By coordinates, so that the sampled queries, and the result, do not depend on the input order.
  std::sort(rp.begin(), rp.end(), [](const Vec3& a, const Vec3& b) {
    return std::tie(a[0], a[1], a[2]) < std::tie(b[0], b[1], b[2]);
  });
  std::vector<double> spacing;
  const std::size_t step = (rp.size() + 127) / 128;
  for (std::size_t i = 0; i < rp.size(); i += step) {
    // The 6th smallest squared distance to the others, by insertion into a sorted 6-row; the
    // points are sorted by x, so the scan in each direction stops where the x gap alone exceeds
    // the 6th distance so far (exact: a nearer point has a smaller x gap).
    std::array<double, 6> six;
    six.fill(std::numeric_limits<double>::infinity());
    auto offer = [&](std::size_t j) {
      const double dx = rp[j][0] - rp[i][0];
      if (!(dx * dx < six[5])) return false;
      const double d = (rp[i] - rp[j]).squaredNorm();
      if (d < six[5]) {
        std::size_t k = 5;
        while (k > 0 && d < six[k - 1]) {
          six[k] = six[k - 1];
          --k;
        }
        six[k] = d;
      }
      return true;
    };
    for (std::size_t j = i + 1; j < rp.size() && offer(j); ++j) {
    }
    for (std::size_t j = i; j > 0 && offer(j - 1); --j) {
    }
    spacing.push_back(std::sqrt(six[5] * std::numbers::pi / 6));
  }
  std::nth_element(spacing.begin(), spacing.begin() + static_cast<std::ptrdiff_t>(spacing.size() / 2), spacing.end());
  const double h = spacing[spacing.size() / 2];
  if (!(h > 0)) return false;
  const double limit2 = (radius * h) * (radius * h);
  std::size_t last = 0;  // the point that covered the previous grid point
  for (const Triangle& t : patch) {
    const Vec3 &a = pos[t[0]], &b = pos[t[1]], &c = pos[t[2]];
    const Vec3 nt = (b - a).cross(c - a);
    if (!(nt.norm() > 0)) continue;
    const Vec3 nu = nt.normalized();
    const double reach = std::max({(b - a).norm(), (c - b).norm(), (a - c).norm()});
    auto covers = [&](std::size_t q, const Vec3& x) {
      const Vec3 d = rp[q] - x;
      const double z = d.dot(nu);
      return std::abs(z) <= reach && !(d.squaredNorm() - z * z > limit2);
    };
    for (int i = 1; i < 8; ++i)
      for (int j = 1; i + j < 8; ++j) {
        const Vec3 x = a + (b - a) * (i / 8.0) + (c - a) * (j / 8.0);
        if (covers(last, x)) continue;
        bool covered = false;
        for (std::size_t q = 0; q < rp.size() && !covered; ++q)
          if (covers(q, x)) covered = true, last = q;
        if (!covered) return true;
      }
  }
  return false;
}

// Min-max-angle triangulation of a polygon loop (site-local ids) by O(m^3) dynamic programming.
// Triangles must be positively oriented in the loop's Newell plane, must not re-create an existing
// edge as a diagonal, and must not duplicate an existing triangle. Returns false when impossible.
// `corner_up` (empty, or one vector per loop position): instead of the Newell plane, a triangle
// must face the sum of its corners' vectors.
bool triangulate_loop(const std::vector<index_t>& loop, const std::vector<Vec3>& pos,
                      const KeyTable& edges, const KeyTable& tri3, std::vector<Triangle>& out,
                      const std::vector<Vec3>& corner_up = {}) {
  const std::size_t m = loop.size();
  if (m < 3) return false;
  // Newell's sum relative to the first corner: the same vector, but sum p_i x p_(i+1) over absolute
  // positions cancels catastrophically far from the origin (a 100 x 100 unit lattice at 2e9 left 68
  // of its hole loops unfilled at 1 hop, 0 at the origin).
  Vec3 nrm = Vec3::Zero();
  const Vec3& o = pos[loop[0]];
  for (std::size_t i = 1; i + 1 < m; ++i) nrm += (pos[loop[i]] - o).cross(pos[loop[i + 1]] - o);
  if (!(nrm.norm() > 0)) return false;
  nrm.normalize();
  const bool per_corner = corner_up.size() == m;
  const double inf = std::numeric_limits<double>::infinity();
  auto diag_ok = [&](std::size_t i, std::size_t j) {
    if (j == i + 1 || (i == 0 && j == m - 1)) return true;  // a loop edge
    return !edges.contains(ekey(loop[i], loop[j]));
  };
  auto tri_cost = [&](std::size_t i, std::size_t k, std::size_t j) {
    const Vec3 &a = pos[loop[i]], &b = pos[loop[k]], &c = pos[loop[j]];
    const Vec3 up = per_corner ? Vec3(corner_up[i] + corner_up[k] + corner_up[j]) : nrm;
    if ((b - a).cross(c - a).dot(up) <= 0) return inf;
    return max_angle(a, b, c);
  };
  std::vector<double> cost(m * m, inf);
  std::vector<std::size_t> split(m * m, 0);
  for (std::size_t i = 0; i + 1 < m; ++i) cost[i * m + i + 1] = 0;
  for (std::size_t len = 2; len < m; ++len)
    for (std::size_t i = 0; i + len < m; ++i) {
      const std::size_t j = i + len;
      if (!diag_ok(i, j)) continue;
      for (std::size_t k = i + 1; k < j; ++k) {
        const double c = std::max({cost[i * m + k], cost[k * m + j], tri_cost(i, k, j)});
        if (c < cost[i * m + j]) {
          cost[i * m + j] = c;
          split[i * m + j] = k;
        }
      }
    }
  if (!(cost[m - 1] < inf)) return false;
  std::vector<std::pair<std::size_t, std::size_t>> stack{{0, m - 1}};
  std::vector<Triangle> tris;
  while (!stack.empty()) {
    const auto [i, j] = stack.back();
    stack.pop_back();
    if (j <= i + 1) continue;
    const std::size_t k = split[i * m + j];
    tris.push_back({loop[i], loop[k], loop[j]});
    stack.emplace_back(i, k);
    stack.emplace_back(k, j);
  }
  for (const Triangle& t : tris) {
    Triangle s = t;
    std::sort(s.begin(), s.end());
    if (tri3.contains((static_cast<std::uint64_t>(s[0]) << 42) ^ (static_cast<std::uint64_t>(s[1]) << 21) ^ s[2])) return false;
  }
  out.insert(out.end(), tris.begin(), tris.end());
  return true;
}

// Triangle key for the "already exists" test of fills. Exact for site ids < 2^21; beyond that two
// triangles may share a key, which can only make a fill be refused, never create a duplicate.
inline std::uint64_t tkey(Triangle t) {
  std::sort(t.begin(), t.end());
  return (static_cast<std::uint64_t>(t[0]) << 42) ^ (static_cast<std::uint64_t>(t[1]) << 21) ^ t[2];
}

// Sites left in no triangle (their umbrella agreed with nobody's; the hole around them was filled
// without them) are put back into the mesh without changing its topology, so that the site and
// its region are used:
//  * split: the site lies over a triangle whose corners are all among its candidates (its 2-ring):
//    its projection falls inside (every barycentric coordinate >= kSplitMargin) and it is within
//    half the triangle's longest edge of its plane; the nearest such triangle is split in three
//    (V+1, E+3, F+2: chi kept). The site's own normal is not consulted: it is what failed.
//  * attach: otherwise a boundary edge (u, v) with both ends among its candidates gets the
//    triangle (v, u, s) when s lies beyond the edge in the plane of the triangle on it, within |uv|
//    of its midpoint (V+1, E+2, F+1: chi and the number of loops kept); the nearest edge wins.
// Sites are handled in coordinate order, each seeing the triangles of those before it:
// deterministic and independent of the input order.
// Sequential: isolated sites are few (12 of 575 on the bunny scan at hops 3). Cost
// O(#isolated * 2-ring size * star size).
void absorb_isolated_sites(std::vector<Triangle>& tris, const std::vector<Vec3>& pos, const std::vector<index_t>& cand,
                           const std::vector<std::size_t>& cand_off, SiteFacesDiagnostics& diag) {
  constexpr double kSplitMargin = 0.02;   // keeps the three new triangles away from zero area
  const std::size_t m = pos.size();
  std::vector<std::uint8_t> used(m, 0);
  for (const Triangle& t : tris)
    for (const index_t v : t) used[v] = 1;
  // Isolated sites in coordinate order, not index order: a shuffled input then absorbs them in
  // the same order (two of them may compete for one triangle or edge).
  std::vector<index_t> isolated;
  for (std::size_t s = 0; s < m; ++s)
    if (!used[s]) isolated.push_back(static_cast<index_t>(s));
  if (isolated.empty()) return;
  std::sort(isolated.begin(), isolated.end(), [&](index_t a, index_t b) {
    for (int c = 0; c < 3; ++c)
      if (pos[a][c] != pos[b][c]) return pos[a][c] < pos[b][c];
    return a < b;
  });
  std::vector<std::vector<index_t>> star(m);
  for (std::size_t t = 0; t < tris.size(); ++t)
    for (const index_t v : tris[t]) star[v].push_back(static_cast<index_t>(t));
  std::unordered_map<std::uint64_t, int> edge_count;
  for (const Triangle& t : tris)
    for (int e = 0; e < 3; ++e) ++edge_count[ekey(t[e], t[(e + 1) % 3])];
  std::vector<index_t> stamp(m, invalid_index);
  std::vector<index_t> seen_tri;
  for (const index_t s : isolated) {
    const index_t tag = s;
    for (std::size_t k = cand_off[s]; k < cand_off[s + 1]; ++k) stamp[cand[k]] = tag;
    const Vec3& x = pos[s];
    double best_split = std::numeric_limits<double>::infinity();
    index_t split_tri = invalid_index;
    double best_attach = std::numeric_limits<double>::infinity();
    std::pair<index_t, index_t> attach_edge{invalid_index, invalid_index};
    seen_tri.clear();
    for (std::size_t k = cand_off[s]; k < cand_off[s + 1]; ++k)
      for (const index_t t : star[cand[k]]) {
        const Triangle& tr = tris[t];
        if (stamp[tr[0]] != tag || stamp[tr[1]] != tag || stamp[tr[2]] != tag) continue;
        if (std::find(seen_tri.begin(), seen_tri.end(), t) != seen_tri.end()) continue;
        seen_tri.push_back(t);
        const Vec3 &a = pos[tr[0]], &b = pos[tr[1]], &c = pos[tr[2]];
        const Vec3 nt = (b - a).cross(c - a);
        const double area2 = nt.norm();
        if (!(area2 > 0)) continue;
        const Vec3 nu = nt / area2;
        const double longest = std::sqrt(std::max({(b - a).squaredNorm(), (c - b).squaredNorm(), (a - c).squaredNorm()}));
        const double h = (x - a).dot(nu);
        const Vec3 q = x - h * nu;
        const double la = (c - b).cross(q - b).dot(nu) / area2, lb = (a - c).cross(q - c).dot(nu) / area2;
        const double lc = 1.0 - la - lb;
        if (std::min({la, lb, lc}) >= kSplitMargin && std::fabs(h) <= 0.5 * longest && std::fabs(h) < best_split) {
          best_split = std::fabs(h);
          split_tri = t;
        }
        for (int e = 0; e < 3; ++e) {
          const index_t u = tr[e], v = tr[(e + 1) % 3], w = tr[(e + 2) % 3];
          if (edge_count[ekey(u, v)] != 1) continue;
          // s must lie beyond (u, v), on the side away from w, in the triangle's plane.
          const Vec3 side = (pos[v] - pos[u]).cross(nu);  // points away from w for a CCW triangle
          const double xs = (x - pos[u]).dot(side), ws = (pos[w] - pos[u]).dot(side);
          if (!(xs > 0 && ws < 0)) continue;
          const double d = (x - 0.5 * (pos[u] + pos[v])).norm();
          if (d <= (pos[v] - pos[u]).norm() && d < best_attach) {
            best_attach = d;
            attach_edge = {u, v};
          }
        }
      }
    if (split_tri != invalid_index) {
      const Triangle tr = tris[split_tri];
      const index_t si = static_cast<index_t>(s);
      tris[split_tri] = {tr[0], tr[1], si};
      const index_t t1 = static_cast<index_t>(tris.size());
      tris.push_back({tr[1], tr[2], si});
      tris.push_back({tr[2], tr[0], si});
      star[tr[2]].erase(std::find(star[tr[2]].begin(), star[tr[2]].end(), split_tri));
      star[tr[0]].push_back(t1 + 1);
      star[tr[1]].push_back(t1);
      star[tr[2]].push_back(t1);
      star[tr[2]].push_back(t1 + 1);
      star[si] = {split_tri, t1, t1 + 1};
      for (int e = 0; e < 3; ++e) edge_count[ekey(si, tr[e])] = 2;
      used[s] = 1;
      ++diag.sites_absorbed;
    } else if (attach_edge.first != invalid_index) {
      const auto [u, v] = attach_edge;
      const index_t si = static_cast<index_t>(s);
      const index_t t = static_cast<index_t>(tris.size());
      tris.push_back({v, u, si});
      star[u].push_back(t);
      star[v].push_back(t);
      star[si] = {t};
      edge_count[ekey(u, v)] = 2;
      edge_count[ekey(u, si)] = 1;
      edge_count[ekey(v, si)] = 1;
      used[s] = 1;
      ++diag.sites_absorbed;
    }
  }
}

// An edge (a, b) of the site mesh whose regions do not touch (no witness: only the 2-ring offered
// it) gives way to the other diagonal (c, d) of its quad (a, b, c), (b, a, d) when (c, d) is
// certified with at least as many witness edges as the quad's weakest side (an uncertified side
// counts 0). Why: the 2-ring is there for quads whose regions meet at one corner (a few witnesses
// on one diagonal, often the wrong one), where the umbrellas' geometry must decide. A pair whose
// interface is as long as the quad's sides' is no corner contact: the sample runs from c's region
// into d's between a and b, so the surface passes over (c, d), and the chord (a, b), whose regions
// do not meet, leaves it. The umbrellas pick such a chord where the sites are sparser than the
// surface is thin (the tangent plane at a reaches past a rim to sites on the far side): on the
// bunny's left ear tip, 5 spacings thick with sites 7-9 apart, front site 13872 joined back sites
// 22435 and 13131 across rim pairs (32706, 32231) and (32231, 36909) of 117 and 112 witnesses
// (the quads' weakest sides: 11), chords 2.6 spacings inside the ear that the reinsertion's
// points kept as fans of long edges (mesh -> source 2.45 spacings; 1.77 after the flips). The
// umbrellas of a quad's corners cannot see this (each projects the four sites into its own plane,
// and in 3D both pairs of a folded quad are Delaunay, so no flip test on lengths decides either),
// which is why it is settled on the mesh, by the regions' evidence.
// The flip is taken only when both new triangles face the quad's vector area (its boundary loop
// a, d, b, c), i.e. the quad is not reflex at a or b in its own plane, and (c, d) is no edge yet;
// it keeps the mesh manifold with the same boundary (only interior edges flip). It orients the
// two new triangles like (a, b, c), which at most moves a non-orientable seam. Each flip turns
// an uncertified edge into a certified one, so there are at most as many flips as uncertified
// edges (38 of 3 700 on the bunny at 2 hops; the sides of a flipped quad are queued again).
// Cost: O(F) for the stars plus O(degree) per uncertified edge.
void flip_uncertified_edges(std::vector<Triangle>& tris, const std::vector<Vec3>& pos, const SiteAdjacency& adjacency,
                            SiteFacesDiagnostics& diag) {
  const std::size_t m = pos.size();
  auto witnesses = [&](index_t x, index_t y) -> std::uint32_t {
    const std::size_t k = adjacency.find(x, y);
    return k == SIZE_MAX ? 0 : adjacency.witnesses[k];
  };
  std::vector<std::vector<index_t>> star(m);
  for (std::size_t t = 0; t < tris.size(); ++t)
    for (const index_t v : tris[t]) star[v].push_back(static_cast<index_t>(t));
  // Triangles on edge (x, y): the common entries of the two stars (at most 2 on a manifold edge).
  auto on_edge = [&](index_t x, index_t y, index_t out[2]) {
    int cnt = 0;
    for (const index_t t : star[x])
      if (std::find(star[y].begin(), star[y].end(), t) != star[y].end()) {
        if (cnt < 2) out[cnt] = t;
        ++cnt;
      }
    return cnt;
  };
  std::vector<std::pair<index_t, index_t>> work;
  for (const Triangle& t : tris)
    for (int e = 0; e < 3; ++e) {
      const index_t x = t[e], y = t[(e + 1) % 3];
      if (x < y && adjacency.find(x, y) == SIZE_MAX) work.emplace_back(x, y);
    }
  // Sorted so that the flips do not depend on the triangles' order (each edge is listed twice).
  std::sort(work.begin(), work.end());
  work.erase(std::unique(work.begin(), work.end()), work.end());
  std::reverse(work.begin(), work.end());  // popped from the back: ascending order
  while (!work.empty()) {
    const auto [x, y] = work.back();
    work.pop_back();
    if (adjacency.find(x, y) != SIZE_MAX) continue;
    index_t on[2];
    if (on_edge(x, y, on) != 2) continue;
    // t0 = (a, b, c) in its cyclic order, t1 the other triangle on (a, b) with apex d.
    const Triangle t0 = tris[on[0]];
    int k = 0;
    while (!((t0[k] == x || t0[k] == y) && (t0[(k + 1) % 3] == x || t0[(k + 1) % 3] == y))) ++k;
    const index_t a = t0[k], b = t0[(k + 1) % 3], c = t0[(k + 2) % 3];
    index_t d = invalid_index;
    for (const index_t v : tris[on[1]])
      if (v != a && v != b) d = v;
    if (d == invalid_index || d == c) continue;
    const std::uint32_t wcd = witnesses(c, d);
    if (wcd == 0) continue;
    const std::uint32_t weakest = std::min({witnesses(a, c), witnesses(b, c), witnesses(a, d), witnesses(b, d)});
    if (wcd < weakest) continue;
    index_t cd_on[2];
    if (on_edge(c, d, cd_on) != 0) continue;
    const Vec3 &pa = pos[a], &pb = pos[b], &pc = pos[c], &pd = pos[d];
    const Vec3 area = (pd - pa).cross(pb - pa) + (pb - pa).cross(pc - pa);  // twice that of the loop a, d, b, c
    if (!((pd - pa).cross(pc - pa).dot(area) > 0 && (pb - pd).cross(pc - pd).dot(area) > 0)) continue;
    const index_t i0 = on[0], i1 = on[1];
    tris[i0] = {a, d, c};
    tris[i1] = {d, b, c};
    star[b].erase(std::find(star[b].begin(), star[b].end(), i0));
    star[d].push_back(i0);
    star[a].erase(std::find(star[a].begin(), star[a].end(), i1));
    star[c].push_back(i1);
    ++diag.uncertified_flips;
    for (const auto& [u, v] : {std::pair{a, c}, std::pair{b, c}, std::pair{a, d}, std::pair{b, d}})
      if (adjacency.find(u, v) == SIZE_MAX) work.emplace_back(std::min(u, v), std::max(u, v));
  }
}

}  // namespace

SiteMesh site_faces(const PointView& points, std::span<const float> normals, const SiteAdjacency& adjacency,
                    std::span<const std::uint8_t> is_boundary, const SiteFacesOptions& options) {
  const std::size_t n = points.size();
  const std::size_t m = adjacency.sites.size();
  if (normals.size() != 3 * n)
    throw Error(ErrorCode::invalid_argument, "site_faces: normals has " + std::to_string(normals.size()) +
                                                 " floats, expected 3 per point (" + std::to_string(3 * n) + ")");
  if (!is_boundary.empty() && is_boundary.size() != n)
    throw Error(ErrorCode::invalid_argument, "site_faces: is_boundary must be empty or have one flag per point");
  if (adjacency.graph.vertex_count() != m)
    throw Error(ErrorCode::invalid_argument, "site_faces: adjacency graph does not match its site list");
  if (!(options.theta_open_deg > 0 && options.theta_open_deg <= 360 && options.max_circumradius_ratio > 0))
    throw Error(ErrorCode::invalid_argument, "site_faces: theta_open_deg must be in (0, 360], max_circumradius_ratio > 0");
  if (!(options.max_slit_width > 0 && std::isfinite(options.max_slit_width)))
    throw Error(ErrorCode::invalid_argument, "site_faces: max_slit_width must be a positive finite number");
  if (!(options.hole_empty_radius >= 0 && std::isfinite(options.hole_empty_radius) &&
        options.hole_empty_radius_most_flagged >= 0 && std::isfinite(options.hole_empty_radius_most_flagged)))
    throw Error(ErrorCode::invalid_argument,
                "site_faces: hole_empty_radius and hole_empty_radius_most_flagged must be finite numbers >= 0");
  for (const index_t s : adjacency.sites)
    if (s >= n) throw Error(ErrorCode::invalid_argument, "site_faces: a site index is >= the point count");

  SiteMesh out;
  auto& diag = out.diagnostics;
  diag.sites = m;
  const CsrGraph& g = adjacency.graph;
  std::vector<Vec3> pos(m);
  for (std::size_t i = 0; i < m; ++i) pos[i] = points.point(adjacency.sites[i]);
  std::vector<std::uint8_t> site_flag(m, 0);
  if (!is_boundary.empty() && adjacency.region_offsets.size() == m + 1)
    for (std::size_t i = 0; i < m; ++i)
      for (std::size_t r = adjacency.region_offsets[i]; r < adjacency.region_offsets[i + 1]; ++r)
        if (is_boundary[adjacency.region_points[r]]) {
          site_flag[i] = 1;
          break;
        }
  const bool use_flags = !is_boundary.empty();

  // ---- 1. umbrellas (parallel, per site independent) ----
  // Candidates of a site: its certified neighbours and theirs (the 2-ring). The hop-metric regions
  // of four sites around a near-co-circular quad touch along only one diagonal; the 2-ring offers
  // the other one too, so each umbrella is the true local Delaunay fan and the geometry, not the
  // accident of which regions touched, decides the diagonal (the same for all three corners).
  std::vector<std::size_t> cand_off(m + 1, 0);
  std::vector<index_t> cand;
  {
    std::vector<index_t> stamp(m, invalid_index);
    for (std::size_t i = 0; i < m; ++i) {
      stamp[i] = static_cast<index_t>(i);
      const std::size_t start = cand.size();
      for (const index_t j : g.neighbours_of(i)) {
        if (stamp[j] != i) stamp[j] = static_cast<index_t>(i), cand.push_back(j);
        for (const index_t k2 : g.neighbours_of(j))
          if (stamp[k2] != i) stamp[k2] = static_cast<index_t>(i), cand.push_back(k2);
      }
      std::sort(cand.begin() + static_cast<std::ptrdiff_t>(start), cand.end());
      cand_off[i + 1] = cand.size();
    }
  }
  Umbrellas U;
  U.nb.assign(cand.size(), invalid_index);
  U.state.assign(cand.size(), 0);
  U.size.assign(m, 0);
  std::vector<std::uint8_t> degenerate(m, 0), truncated(m, 0);
  const double cos_open_limit = options.theta_open_deg * std::numbers::pi / 180.0;
  tbb::enumerable_thread_specific<CellScratch> scratch;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 16), [&](const tbb::blocked_range<std::size_t>& range) {
    CellScratch& sc = scratch.local();
    for (std::size_t i = range.begin(); i < range.end(); ++i) {
      const std::size_t pa = adjacency.sites[i];
      Vec3 nrm(normals[3 * pa], normals[3 * pa + 1], normals[3 * pa + 2]);
      const std::span<const index_t> row{cand.data() + cand_off[i], cand_off[i + 1] - cand_off[i]};
      if (!(nrm.norm() > 0) || !nrm.allFinite() || row.size() < 2) {
        degenerate[i] = 1;
        continue;
      }
      nrm.normalize();
      int ax = 0;
      for (int d = 1; d < 3; ++d)
        if (std::fabs(nrm[d]) < std::fabs(nrm[ax])) ax = d;
      const Vec3 u = Vec3::Unit(ax).cross(nrm).normalized();
      const Vec3 v = nrm.cross(u);
      sc.order.clear();
      for (const index_t j : row) {
        const double d2 = (pos[j] - pos[i]).squaredNorm();
        if (d2 > 0) sc.order.emplace_back(d2, j);
      }
      std::sort(sc.order.begin(), sc.order.end());
      if (sc.order.size() > static_cast<std::size_t>(kMaxCellNeighbours)) {
        sc.order.resize(static_cast<std::size_t>(kMaxCellNeighbours));
        truncated[i] = 1;
      }
      if (sc.order.size() < 2) {
        degenerate[i] = 1;
        continue;
      }
      sc.cell.reset(4.0 * std::sqrt(sc.order.back().first));
      sc.id_to_nb.assign(4, invalid_index);
      sc.offsets.clear();
      for (const auto& [d2, j] : sc.order) {
        const Vec3 d = pos[j] - pos[i];
        const detail::HalfPlane h{d.dot(u), d.dot(v), 0.5 * d2};
        if (sc.cell.clip(h) == ClipOutcome::clipped) sc.id_to_nb.push_back(j);
      }
      // Walk the polygon: edge t has plane edge_plane(t); vertex t joins edges t and t+1.
      const int np = sc.cell.size();
      int first = -1;
      for (int t = 0; t < np; ++t)
        if (sc.cell.edge_plane(t) >= 4) {
          first = t;
          break;
        }
      if (first < 0) {
        degenerate[i] = 1;
        continue;
      }
      const std::size_t base = cand_off[i];
      std::uint32_t cnt = 0;
      // Collect neighbour edges in CCW order starting at `first`; a wedge is bounded iff the next
      // polygon edge is also a neighbour edge (no box side in between).
      for (int s = 0; s < np; ++s) {
        const int t = (first + s) % np;
        const int id = sc.cell.edge_plane(t);
        if (id < 4) continue;
        const index_t b = sc.id_to_nb[static_cast<std::size_t>(id)];
        U.nb[base + cnt] = b;
        const int t1 = (t + 1) % np;
        const int id1 = sc.cell.edge_plane(t1);
        std::uint8_t st = 0;
        if (id1 >= 4) {
          const index_t c = sc.id_to_nb[static_cast<std::size_t>(id1)];
          const CellVertex& cv = sc.cell.vertex(t);
          const Vec3 db = pos[b] - pos[i], dc = pos[c] - pos[i];
          const double rmax = options.max_circumradius_ratio * std::sqrt(std::max(db.squaredNorm(), dc.squaredNorm()));
          const double bx = db.dot(u), by = db.dot(v), cx = dc.dot(u), cy = dc.dot(v);
          double ang = std::atan2(bx * cy - by * cx, bx * cx + by * cy);
          if (ang < 0) ang += 2 * std::numbers::pi;
          const bool far = !(cv.x * cv.x + cv.y * cv.y <= rmax * rmax);
          const bool wide = ang > cos_open_limit;
          st = (!far && !wide) ? 1 : 0;
        }
        U.state[base + cnt] = st;
        ++cnt;
      }
      U.size[i] = cnt;
      if (cnt < 2) {
        // One neighbour edge: no wedge can be a triangle.
        for (std::uint32_t k = 0; k < cnt; ++k) U.state[base + k] = 0;
      }
    }
  });
  for (std::size_t i = 0; i < m; ++i) {
    diag.degenerate_sites += degenerate[i];
    diag.truncated_umbrellas += truncated[i];
    for (std::uint32_t k = 0; k < U.size[i]; ++k) {
      diag.proposed_wedges += U.state[cand_off[i] + k] == 1;
      diag.open_wedges += U.state[cand_off[i] + k] == 0;
    }
  }

  // ---- 2. consensus ----
  // proposes(s, x, y): x, y consecutive (either order) in s's umbrella with that wedge proposed.
  auto proposes = [&](index_t s, index_t x, index_t y) {
    const std::size_t base = cand_off[s];
    const std::uint32_t k = U.size[s];
    for (std::uint32_t p = 0; p < k; ++p) {
      if (U.nb[base + p] != x) continue;
      const std::uint32_t nx = (p + 1) % k, pv = (p + k - 1) % k;
      if (U.nb[base + nx] == y && U.state[base + p] != 0) return true;
      if (U.nb[base + pv] == y && U.state[base + pv] != 0) return true;
      return false;
    }
    return false;
  };
  std::vector<std::uint8_t> kept(cand.size(), 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 64), [&](const tbb::blocked_range<std::size_t>& range) {
    for (std::size_t i = range.begin(); i < range.end(); ++i) {
      const std::size_t base = cand_off[i];
      const std::uint32_t k = U.size[i];
      for (std::uint32_t p = 0; p < k; ++p) {
        if (U.state[base + p] == 0) continue;
        const index_t b = U.nb[base + p], c = U.nb[base + (p + 1) % k];
        if (proposes(b, c, static_cast<index_t>(i)) && proposes(c, static_cast<index_t>(i), b)) kept[base + p] = 1;
      }
    }
  });
  std::vector<Triangle> tris;  // site-local ids while repairing
  for (std::size_t i = 0; i < m; ++i) {
    const std::size_t base = cand_off[i];
    const std::uint32_t k = U.size[i];
    for (std::uint32_t p = 0; p < k; ++p) {
      if (!kept[base + p]) continue;
      const index_t b = U.nb[base + p], c = U.nb[base + (p + 1) % k];
      if (i < b && i < c) tris.push_back({static_cast<index_t>(i), b, c});
    }
  }
  diag.consensus_triangles = tris.size();

  KeyTable edge_tri;  // edge -> one triangle on it (also the edge set of the fills' diagonal test)
  KeyTable tri3;      // sorted corner triple -> a triangle with those corners
  auto index_mesh = [&]() {
    edge_tri.clear_for(3 * tris.size());
    tri3.clear_for(tris.size());
    for (std::size_t t = 0; t < tris.size(); ++t) {
      for (int e = 0; e < 3; ++e) edge_tri.insert(ekey(tris[t][e], tris[t][(e + 1) % 3]), static_cast<index_t>(t));
      tri3.insert(tkey(tris[t]), static_cast<index_t>(t));
    }
  };
  // Fills are checked against the BFS orientation of the mesh around them: the patch traverses
  // every loop edge in loop order, so each triangle already on a loop edge must traverse it the
  // other way (else the patch is reversed). Mixed directions mean the loop runs around a fold or
  // joins two fans of opposite orientation at a pinch: gluing a disk there would make an orientable
  // surface non-orientable (seen on a torus), so such loops are refused.
  orient_triangles(tris);
  index_mesh();
  auto traverses = [&](index_t t, index_t a, index_t b) {
    for (int e = 0; e < 3; ++e)
      if (tris[t][e] == a && tris[t][(e + 1) % 3] == b) return true;
    return false;
  };
  // Sites on the rim of a hole kept open (below): boundary evidence from then on.
  std::vector<std::uint8_t> hole_rim(m, 0);
  std::vector<index_t> near_scratch;
  std::vector<Vec3> point_scratch;
  auto site_open_evidence = [&](index_t s) {
    if (hole_rim[s]) return true;
    if (use_flags && !site_flag[s]) return false;
    for (std::uint32_t p = 0; p < U.size[s]; ++p)
      if (U.state[cand_off[s] + p] == 0) return true;
    return false;
  };
  auto try_fill = [&](const std::vector<index_t>& loop, std::size_t evidence) {
    const bool long_loop = loop.size() > options.max_fill_loop;
    if (loop.size() < 3 || loop.size() > std::max(options.max_fill_loop, options.max_fill_loop_narrow) ||
        2 * evidence >= loop.size())
      return;
    std::size_t flagged_sites = 0;  // sites whose regions hold a φ-stage boundary flag
    for (const index_t s : loop) flagged_sites += use_flags ? site_flag[s] : 0;
    if (long_loop) {
      // A real hole's rim lies on the sample front, where the φ stage flags points; a slit the
      // umbrellas left open lies inside the sample. Open wedges are no evidence at this length (a
      // coarse site ring around a narrow real hole has few), so the flags alone decide.
      if (!use_flags || 2 * flagged_sites >= loop.size()) return;
    }
    std::vector<index_t> sorted_loop = loop;
    std::sort(sorted_loop.begin(), sorted_loop.end());
    if (std::adjacent_find(sorted_loop.begin(), sorted_loop.end()) != sorted_loop.end()) return;
    int along = 0, against = 0;
    for (std::size_t i = 0; i < loop.size(); ++i) {
      const index_t a = loop[i], b = loop[(i + 1) % loop.size()];
      const index_t on = edge_tri.find(ekey(a, b));
      if (on == invalid_index) return;  // not a loop of mesh edges
      (traverses(on, a, b) ? along : against) += 1;
    }
    if (along > 0 && against > 0) return;
    std::vector<Triangle> add;
    if (!triangulate_loop(loop, pos, edge_tri, tri3, add)) {
      // A loop around a curved patch (a cap's rim) can fold over itself in its Newell plane, and
      // then no triangulation is positive there. Second try: each patch triangle must face the
      // mesh beside its corners - the normals of the triangles on the loop edges at each corner,
      // turned to the patch's traversal (the patch runs along the loop; those triangles against
      // it when `along` is 0, with it otherwise, and the patch is reversed below).
      std::vector<Vec3> up(loop.size(), Vec3::Zero());
      const double sign = along > 0 ? -1.0 : 1.0;
      for (std::size_t i = 0; i < loop.size(); ++i) {
        const index_t a = loop[i], b = loop[(i + 1) % loop.size()];
        const Triangle& t = tris[edge_tri.find(ekey(a, b))];
        Vec3 nt = (pos[t[1]] - pos[t[0]]).cross(pos[t[2]] - pos[t[0]]);
        if (!(nt.norm() > 0)) return;
        nt = sign * nt.normalized();
        up[i] += nt;
        up[(i + 1) % loop.size()] += nt;
      }
      add.clear();
      if (!triangulate_loop(loop, pos, edge_tri, tri3, add, up)) return;
    }
    // A real hole, not a disagreement: the loop's sites' regions hold boundary-flagged points and
    // the patch would cover an empty disk of more than hole_empty_radius local spacings (all sites
    // flagged) or hole_empty_radius_most_flagged (one or two, at most a quarter, unflagged: flags
    // along a rim of a random sample have gaps). Inside a disagreement hole the loop's regions hold
    // sample points all over the patch. Measured (largest empty radius of a fill, in spacings, on
    // area-uniform 1e5 samples of 13 libcgal-demo meshes at every hop count): all sites flagged
    // 1.2-1.9; one or two unflagged up to 3.5 (a 3-hop round); holes of 5 and 8 spacings' radius
    // cut out of a blue-noise sphere 3.4-3.8 and 5.5-6.0, of 8 in a uniform random one 5.5-6.5
    // with 1-2 rim sites unflagged - all of which the fill used to close. Why 2.5 and not lower:
    // in a uniform random sample an empty disk of radius r (in spacings) has probability
    // ~exp(-pi r^2) per spacing squared, so the largest gap of N points grows as sqrt(ln N / pi):
    // 1.9 at 1e5 (as measured), 2.1 at 1e6, 2.3 at 3e7; 2.5 is reached only past 3e8 points
    // (1e6-point uniform samples of armadillo and bull: 1241 and 611 fills, none kept open).
    const std::size_t unflagged_sites = loop.size() - flagged_sites;
    const bool all_flagged = unflagged_sites == 0;
    const bool most_flagged = all_flagged || (options.hole_empty_radius_most_flagged > 0 && unflagged_sites <= 2 &&
                                              4 * flagged_sites >= 3 * loop.size());
    if (use_flags && options.hole_empty_radius > 0 && adjacency.region_offsets.size() == m + 1 && most_flagged &&
        covers_empty_disk(loop, add, pos, points, adjacency,
                          all_flagged ? options.hole_empty_radius : options.hole_empty_radius_most_flagged,
                          near_scratch, point_scratch)) {
      ++diag.holes_kept_open;
      for (const index_t s : loop) hole_rim[s] = 1;
      return;
    }
    if (long_loop) {
      // Longer than max_fill_loop: only a slit (no patch edge longer than max_slit_width times the
      // loop's longest edge). A round hole of that many sites is several site spacings across and
      // the sample resolves it; the rows of disagreeing umbrellas that leave long loops inside the
      // sample leave narrow ones.
      double longest = 0;
      for (std::size_t i = 0; i < loop.size(); ++i)
        longest = std::max(longest, (pos[loop[i]] - pos[loop[(i + 1) % loop.size()]]).squaredNorm());
      const double limit = options.max_slit_width * options.max_slit_width * longest;
      for (const Triangle& t : add)
        for (int e = 0; e < 3; ++e)
          if ((pos[t[e]] - pos[t[(e + 1) % 3]]).squaredNorm() > limit) return;
    }
    ++diag.holes_filled;
    diag.fill_triangles += add.size();
    for (Triangle t : add) {
      if (along > 0) std::swap(t[1], t[2]);
      const index_t id = static_cast<index_t>(tris.size());
      tris.push_back(t);
      for (int e = 0; e < 3; ++e) edge_tri.insert(ekey(t[e], t[(e + 1) % 3]), id);
      tri3.insert(tkey(t), id);
    }
  };

  // ---- 3a. holes from umbrella gaps ----
  {
    // Gap corners per site: (site, start neighbour, end neighbour, open).
    struct Corner {
      index_t s, a, b;
      bool open;
    };
    std::vector<std::size_t> coff(m + 1, 0);
    std::vector<Corner> corners;
    for (std::size_t i = 0; i < m; ++i) {
      const std::size_t base = cand_off[i];
      const std::uint32_t k = U.size[i];
      std::uint32_t nk = 0;
      for (std::uint32_t p = 0; p < k; ++p) nk += kept[base + p];
      if (nk > 0 && nk < k) {
        for (std::uint32_t p = 0; p < k; ++p) {
          // A gap starts after a kept wedge p-1 at neighbour p.
          const std::uint32_t pv = (p + k - 1) % k;
          if (!kept[base + pv] || kept[base + p]) continue;
          std::uint32_t e = p;
          bool open = false;
          while (!kept[base + e]) {
            open |= U.state[base + e] == 0;
            e = (e + 1) % k;
          }
          corners.push_back({static_cast<index_t>(i), U.nb[base + p], U.nb[base + e],
                             open && (!use_flags || site_flag[i] != 0)});
        }
      }
      coff[i + 1] = corners.size();
    }
    std::vector<std::uint8_t> done(corners.size(), 0);
    auto corner_at = [&](index_t s, index_t from) -> std::size_t {
      for (std::size_t c = coff[s]; c < coff[s + 1]; ++c)
        if (corners[c].a == from || corners[c].b == from) return c;
      return SIZE_MAX;
    };
    std::vector<index_t> loop;
    for (std::size_t c0 = 0; c0 < corners.size(); ++c0) {
      if (done[c0]) continue;
      loop.clear();
      std::size_t evidence = 0;
      std::size_t c = c0;
      index_t prev = corners[c0].a;
      bool closed = false;
      while (c != SIZE_MAX && !done[c]) {
        done[c] = 1;
        loop.push_back(corners[c].s);
        evidence += corners[c].open;
        const index_t next = corners[c].a == prev ? corners[c].b : corners[c].a;
        prev = corners[c].s;
        c = corner_at(next, prev);
        if (c == c0) closed = true;
      }
      if (closed) try_fill(loop, evidence);
    }
  }

  // ---- 3b. pinch removal and generic loop fill ----
  for (int round = 0; round < options.repair_rounds; ++round) {
    const std::size_t removed = remove_pinches(tris);
    diag.pinch_triangles_removed += removed;
    orient_triangles(tris);
    index_mesh();
    const std::size_t before = diag.holes_filled;
    for (const auto& loop : boundary_loops(tris)) {
      std::size_t evidence = 0;
      for (const index_t s : loop) evidence += site_open_evidence(s);
      try_fill(loop, evidence);
    }
    if (diag.holes_filled == before && removed == 0) break;
  }
  diag.pinch_triangles_removed += remove_pinches(tris);

  // ---- 3c. isolated sites ----
  absorb_isolated_sites(tris, pos, cand, cand_off, diag);

  // ---- 3d. chords the umbrellas chose over a certified pair ----
  flip_uncertified_edges(tris, pos, adjacency, diag);

  // ---- 4. orientation, loops, output in point indices ----
  const OrientationReport orep = orient_triangles(tris);
  diag.components = orep.components;
  diag.non_orientable_components = orep.non_orientable_components;
  out.orientable = orep.orientable();
  std::vector<std::uint8_t> used(m, 0);
  for (const Triangle& t : tris)
    for (const index_t s : t) used[s] = 1;
  for (std::size_t i = 0; i < m; ++i) diag.isolated_sites += used[i] == 0;
  out.boundary_loops = boundary_loops(tris);
  // Counted on the result, not per attempt: a loop refused in one round may be filled in the next
  // (or be re-tried several times), so only the loops still open and still eligible are holes.
  for (const auto& loop : out.boundary_loops) {
    std::size_t evidence = 0;
    for (const index_t s : loop) evidence += site_open_evidence(s);
    const bool interior = 2 * evidence < loop.size();
    diag.interior_loops += interior;
    diag.holes_not_filled += interior && loop.size() >= 3 && loop.size() <= options.max_fill_loop;
  }
  for (auto& loop : out.boundary_loops)
    for (auto& s : loop) s = adjacency.sites[s];
  out.triangles = std::move(tris);
  for (auto& t : out.triangles)
    for (auto& s : t) s = adjacency.sites[s];
  return out;
}

}  // namespace lfsrecon
