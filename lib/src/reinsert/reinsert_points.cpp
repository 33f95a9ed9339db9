// Step 7: reinsertion by location walk, split/attach and intrinsic Lawson flips (see
// reinsert_points.hpp).
#include "lfsrecon/reinsert/reinsert_points.hpp"
#include "insertion_order.hpp"

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>
#include <tuple>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/subsample/hop_stable_subsample.hpp"
#include "../core/memory_layout.hpp"
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>

namespace lfsrecon {
namespace {

using Vec3 = Eigen::Vector3d;
constexpr double kFlipTol = 1e-10;            // cot-sum slack: co-circular quads must not flip back and forth
constexpr std::size_t kSearchTriangles = 96;  // fallback search: triangles around the walk's start

// Eigen's cross() of two difference expressions was an out-of-line call at every use (5% of the
// stage's instructions, callgrind); these are its products and differences in its order, inline,
// so the bits are the same (-ffp-contract=off: no fused multiply-adds either way).
inline Vec3 cross3(const Vec3& a, const Vec3& b) {
  return Vec3(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]);
}
// (k + 1) % 3 and (k + 2) % 3 for a slot k in 0..2 without the signed modulo (a multiply and
// shifts per use on the flip and walk paths).
constexpr int next3(int k) { return k == 2 ? 0 : k + 1; }
constexpr int prev3(int k) { return k == 0 ? 2 : k - 1; }

// Triangle mesh with edge adjacency (adj[t][k] = triangle across edge (T[t][k], T[t][k+1])) and one
// incident triangle per vertex. Orientation-free navigation (finds edges by vertex sets), so a
// non-orientable mesh is handled; flips refuse seam edges.
// The mesh itself; FlipMesh objects operate on it. Several FlipMesh workers share one during the
// region-parallel phase, each confined to its own region's triangles (see RegionGuard).
// The points, read in place when the view holds packed doubles (reconstruct's working copy: a
// second copy here was 24 bytes per point at the pipeline's memory peak), else copied once.
class PointArray {
 public:
  explicit PointArray(const PointView& v) : n_(v.size()) {
    if (v.scalar_type() == ScalarType::f64 && v.stride_bytes() == 3 * sizeof(double)) {
      xyz_ = static_cast<const double*>(v.data());
      return;
    }
    owned_.resize(3 * n_);
    for (std::size_t i = 0; i < n_; ++i)
      for (int d = 0; d < 3; ++d) owned_[3 * i + static_cast<std::size_t>(d)] = v.coord(i, d);
    xyz_ = owned_.data();
  }
  PointArray(const PointArray&) = delete;  // xyz_ may point into owned_
  PointArray& operator=(const PointArray&) = delete;
  [[nodiscard]] Vec3 operator[](std::size_t i) const { return Vec3(xyz_[3 * i], xyz_[3 * i + 1], xyz_[3 * i + 2]); }
  [[nodiscard]] std::size_t size() const noexcept { return n_; }

 private:
  std::vector<double> owned_;
  const double* xyz_ = nullptr;
  std::size_t n_ = 0;
};

struct MeshArrays {
  explicit MeshArrays(const PointView& points) : P(points), vt(P.size(), invalid_index) {}
  PointArray P;
  std::vector<Triangle> T;
  std::vector<std::array<index_t, 3>> A;
  std::vector<index_t> vt;
  std::span<const float> N;  // PCA normals (3 per point, unoriented) or empty
  std::span<const std::uint8_t> F;  // the φ stage's boundary flags (1 per point) or empty
};

// Confinement of a worker to one region of the region-parallel phase. Blocks own vertices (by
// their site) and triangles (site triangles whose three vertices are the block's; the block's
// slot range for new ones). A confined worker reads only its own triangles and, around its own
// vertices, the shared triangles between blocks (their T never changes in the parallel phase, and
// an edge slot with an own vertex is adjacent only to own or shared triangles, so only this block
// writes it); it writes only its own triangles, those slots, and vt of its own vertices. Any
// operation that would need more is refused before it changes anything, and the point is
// deferred to the sequential phase. So the blocks never race and each block's result depends on
// its own points only: the same for any thread count.
struct RegionGuard {
  std::span<const std::uint16_t> tri_block, vert_block;
  std::uint16_t block = 0;
  index_t next_slot = 0, end_slot = 0;
};

class FlipMesh {
 public:
  FlipMesh(MeshArrays& m, const ReinsertOptions& opt) : P(m.P), T(m.T), A(m.A), vt(m.vt), N(m.N), F(m.F), opt_(opt) {}

  const PointArray& P;
  std::vector<Triangle>& T;
  std::vector<std::array<index_t, 3>>& A;
  std::vector<index_t>& vt;
  std::span<const float>& N;
  std::span<const std::uint8_t>& F;
  ReinsertDiagnostics d;
  std::size_t flip_cap = 0;  // on d.flips; a block's worker starts at 0, so its cap is per block
  RegionGuard region;

  bool guarded() const { return !region.tri_block.empty(); }
  bool own(index_t t) const { return !guarded() || region.tri_block[t] == region.block; }
  bool own_vertex(index_t v) const { return !guarded() || region.vert_block[v] == region.block; }
  // First of m new triangle slots (contents to be set by the caller).
  index_t new_triangles(index_t m) {
    if (guarded()) {
      const index_t s = region.next_slot;
      region.next_slot += m;
      return s;
    }
    const index_t s = static_cast<index_t>(T.size());
    T.resize(T.size() + m);
    A.resize(A.size() + m);
    return s;
  }

  void build(const std::vector<Triangle>& tris) {
    T = tris;
    A.assign(T.size(), {invalid_index, invalid_index, invalid_index});
    struct He {
      std::uint64_t key;
      index_t t;
      std::uint32_t k;
    };
    std::vector<He> he;
    he.reserve(3 * T.size());
    for (std::size_t t = 0; t < T.size(); ++t)
      for (std::uint32_t k = 0; k < 3; ++k) {
        const index_t a = T[t][k], b = T[t][(k + 1) % 3];
        he.push_back({a < b ? (std::uint64_t{a} << 32 | b) : (std::uint64_t{b} << 32 | a), static_cast<index_t>(t), k});
        vt[a] = static_cast<index_t>(t);
      }
    std::sort(he.begin(), he.end(), [](const He& x, const He& y) { return std::tie(x.key, x.t, x.k) < std::tie(y.key, y.t, y.k); });
    for (std::size_t i = 0; i < he.size();) {
      std::size_t e = i;
      while (e < he.size() && he[e].key == he[i].key) ++e;
      if (e - i == 2) {
        A[he[i].t][he[i].k] = he[i + 1].t;
        A[he[i + 1].t][he[i + 1].k] = he[i].t;
      }
      i = e;
    }
  }

  // Breadth-first re-orientation from the first triangle of each component, which keeps its
  // orientation: an orientable component comes out as it went in (or reversed, if the caller's
  // was inconsistent), a non-orientable one gets its seam where this canonical order puts it.
  void orient_by_bfs() {
    std::vector<std::uint8_t> seen(T.size(), 0);
    std::vector<index_t> queue;
    for (std::size_t s = 0; s < T.size(); ++s) {
      if (seen[s]) continue;
      seen[s] = 1;
      queue.assign(1, static_cast<index_t>(s));
      for (std::size_t q = 0; q < queue.size(); ++q) {
        const index_t t = queue[q];
        for (int k = 0; k < 3; ++k) {
          const index_t u = A[t][k];
          if (u == invalid_index || seen[u]) continue;
          seen[u] = 1;
          const int ku = slot_of_edge(u, T[t][k], T[t][(k + 1) % 3]);
          if (ku >= 0 && T[u][ku] == T[t][k]) {
            std::swap(T[u][1], T[u][2]);
            std::swap(A[u][0], A[u][2]);
          }
          queue.push_back(u);
        }
      }
    }
  }

  static int slot_of_vertex(const Triangle& t, index_t v) { return t[0] == v ? 0 : t[1] == v ? 1 : t[2] == v ? 2 : -1; }
  // Slot of undirected edge {a,b} in triangle t, or -1.
  // (The first matching slot, as a loop over k would give; unrolled and branch-light: this was
  // the stage's most executed line.)
  int slot_of_edge(index_t t, index_t a, index_t b) const {
    const Triangle& tr = T[t];
    const bool a0 = tr[0] == a, a1 = tr[1] == a, a2 = tr[2] == a;
    const bool b0 = tr[0] == b, b1 = tr[1] == b, b2 = tr[2] == b;
    if ((a0 & b1) | (b0 & a1)) return 0;
    if ((a1 & b2) | (b1 & a2)) return 1;
    if ((a2 & b0) | (b2 & a0)) return 2;
    return -1;
  }
  void relink(index_t u, index_t a, index_t b, index_t from, index_t to) {
    if (u == invalid_index) return;
    const int k = slot_of_edge(u, a, b);
    if (k >= 0 && A[u][k] == from) A[u][k] = to;
  }
  Vec3 normal(index_t t) const {
    const Vec3 &a = P[T[t][0]], &b = P[T[t][1]], &c = P[T[t][2]];
    return cross3(b - a, c - a);
  }

  // True if a and b are joined by an edge: rotate around a through its fan (both directions).
  bool has_edge(index_t a, index_t b) const {
    const index_t t0 = vt[a];
    if (t0 == invalid_index) return false;
    const int ka0 = slot_of_vertex(T[t0], a);
    for (int dir = 0; dir < 2; ++dir) {
      index_t t = t0;
      // Leave t0 through the edge (a, T[t0][k+1]) for dir 0 and (a, T[t0][k+2]) for dir 1.
      int k = ka0;
      index_t q = T[t][dir == 0 ? next3(ka0) : prev3(ka0)];
      for (std::size_t guard = 0; guard < 4096; ++guard) {
        // The edges of t at a are slot k = (a, n1) and slot k - 1 = (n2, a): the edge (a, q)
        // to leave by is one of them (slot_of_edge without the search).
        const index_t n1 = T[t][next3(k)], n2 = T[t][prev3(k)];
        if (n1 == b || n2 == b) return true;
        const int e = q == n1 ? k : prev3(k);
        const index_t u = A[t][e];
        if (u == invalid_index) break;
        if (u == t0) return false;  // closed fan fully visited
        const int ku = slot_of_vertex(T[u], a);
        const index_t r1 = T[u][next3(ku)], r2 = T[u][prev3(ku)];
        q = r1 == q ? r2 : r1;
        t = u;
        k = ku;
      }
    }
    return false;
  }

  // cot of the angle between e1 and e2 given their dot product dt (+-1e300 when they are parallel).
  static double cot(const Vec3& e1, const Vec3& e2, double dt) {
    const double c = cross3(e1, e2).norm();
    if (!(c > 0)) return dt < 0 ? -1e300 : 1e300;
    return dt / c;
  }
  // Whether edge (x, y) with apexes p and w across it fails the intrinsic Delaunay test
  // cot(angle at p) + cot(angle at w) >= -kFlipTol. Where neither angle is obtuse (both dot
  // products >= 0, so both cotangents are) it holds without the two square roots: that is most
  // edges of a good mesh, and this test runs on every edge of every legalisation and global pass.
  bool fails_delaunay(index_t p, index_t x, index_t y, index_t w) const {
    const Vec3 pp = P[p], pw = P[w];
    const Vec3 e1 = P[x] - pp, e2 = P[y] - pp, f1 = P[y] - pw, f2 = P[x] - pw;
    const double d1 = e1.dot(e2), d2 = f1.dot(f2);
    if (d1 >= 0 && d2 >= 0) return false;
    return cot(e1, e2, d1) + cot(f1, f2, d2) < -kFlipTol;
  }

  bool allow_fallback = false;  // last retry round: attach even where the mesh folds already
  Vec3 pca(index_t v) const { return Vec3(N[3 * v], N[3 * v + 1], N[3 * v + 2]); }
  bool has_pca() const { return N.size() == 3 * P.size(); }

  // Whether replacing (x, y) of (x, y, p) | (y, x, w) by (p, w) keeps one sheet (no fold, no
  // overlap). Inside the mesh: the new normals must agree with each other (fold_cos) and with the
  // old pair. On a quad next to the boundary, with PCA normals: the quad must be convex in the
  // tangent plane of their average (then the new triangles cannot overlap) and each new triangle
  // within acos(kSheetCos) of the normals of its vertices; the triangles' own normals are not used
  // there because along a curved boundary the quads are slivers whose normals say nothing. (The
  // PCA test everywhere refuses good flips of the large quads of a coarse curved mesh: torus
  // mesh -> surface error 0.05 -> 0.96 spacing; measured.)
  // n.dot(m) > 1e-10 |n| |m| (l = |n|), tested without square roots: then n also makes a
  // positive product with m's normalisation plus any other such unit vector, whatever the
  // rounding (its error is ~1e-15 |n|), so the normalisations need not be computed.
  static bool clearly_positive(const Vec3& n, double l, const Vec3& m) {
    const double d = n.dot(m);
    return d > 0 && d * d > 1e-20 * (l * l) * m.squaredNorm();
  }
  // The old-normals test: n1, n2 within fold_cos of each other and both on the side of the sum of
  // the old triangles' unit normals. Where both make a clear positive product with both old
  // normals (nearly every flip of a good mesh) the sum's sign is known and its two square roots
  // and six divisions are skipped; else it is computed as before.
  bool old_normals_ok(const Vec3& n1, const Vec3& n2, double l1, double l2, index_t t, index_t u) const {
    if (!(n1.dot(n2) >= opt_.fold_cos * l1 * l2)) return false;
    const Vec3 nt = normal(t), nu = normal(u);
    if (clearly_positive(n1, l1, nt) && clearly_positive(n1, l1, nu) && clearly_positive(n2, l2, nt) &&
        clearly_positive(n2, l2, nu))
      return true;
    const Vec3 n_old = nt.normalized() + nu.normalized();
    return n1.dot(n_old) > 0 && n2.dot(n_old) > 0;
  }
  bool flip_keeps_sheet(index_t x, index_t y, index_t p, index_t w, index_t t, index_t u) const {
    const Vec3 n1 = cross3(P[x] - P[p], P[w] - P[p]);  // (p, x, w)
    const Vec3 n2 = cross3(P[y] - P[w], P[p] - P[w]);  // (w, y, p)
    const double l1 = n1.norm(), l2 = n2.norm();
    if (!(l1 > 0 && l2 > 0)) return false;
    // The old-normals test decides unless the PCA test below does (next to the boundary).
    if (!has_pca()) return old_normals_ok(n1, n2, l1, l2, t, u);
    bool near_boundary = false;
    for (int e = 0; e < 3; ++e) near_boundary = near_boundary || A[t][e] == invalid_index || A[u][e] == invalid_index;
    if (!near_boundary) return old_normals_ok(n1, n2, l1, l2, t, u);
    if (n1.dot(n2) <= 0) return false;
    return tangent_flip_ok(x, y, p, w, [&](index_t v) { return pca(v); });
  }

  // Flips edge slot k of t if it is not locally Delaunay and the flip is allowed. Returns the two
  // new triangles through `out` (t, u) when flipped.
  bool try_flip(index_t t, int k, index_t& u_out) {
    const index_t u = A[t][k];
    if (u == invalid_index) return false;
    if (!own(u)) {  // another block's edge: flipped after the round (see border_edges)
      border_edges.emplace_back(t, k);
      return false;
    }
    const index_t x = T[t][k], y = T[t][next3(k)], p = T[t][prev3(k)];
    int ku = slot_of_edge(u, x, y);
    if (ku < 0) return false;
    if (T[u][ku] == x) {
      // Same direction in both: the seam of a non-orientable mesh (orientable meshes have none,
      // the site mesh is BFS-oriented). Reversing u moves the seam onto u's other two edges, which
      // is as valid; without it the long site edges along the seam could never be flipped away.
      std::swap(T[u][1], T[u][2]);
      std::swap(A[u][0], A[u][2]);
      ++d.seam_moves;
      note_changed(u);
      ku = slot_of_edge(u, x, y);
    }
    const index_t w = T[u][prev3(ku)];
    if (w == p) return false;
    if (!fails_delaunay(p, x, y, w)) return false;
    if (d.flips >= flip_cap) {
      d.flip_cap_reached = true;
      return false;
    }
    if (!flip_keeps_sheet(x, y, p, w, t, u)) {
      ++d.flips_refused_fold;
      return false;
    }
    if (p == legal_p ? link_has(p, w) : has_edge(p, w)) {
      ++d.flips_refused_existing;
      return false;
    }
    apply_flip(t, k, u, ku);
    if (p == link_of) link_.push_back(w);
    ++d.flips;
    u_out = u;
    return true;
  }

  // Replaces (x, y) of t = (x, y, p) | u = (y, x, w) (edge slots k in t, ku in u, opposite
  // directions) by (p, w): t becomes (p, x, w), u becomes (w, y, p); adjacency and vt follow.
  void apply_flip(index_t t, int k, index_t u, int ku) {
    const index_t x = T[t][k], y = T[t][next3(k)], p = T[t][prev3(k)], w = T[u][prev3(ku)];
    const index_t a_yp = A[t][next3(k)], a_px = A[t][prev3(k)];
    const index_t a_xw = A[u][next3(ku)], a_wy = A[u][prev3(ku)];
    for (const index_t c : {t, u, a_xw, a_yp}) note_changed(c);
    T[t] = {p, x, w};
    A[t] = {a_px, a_xw, u};
    T[u] = {w, y, p};
    A[u] = {a_wy, a_yp, t};
    relink(a_xw, x, w, u, t);
    relink(a_yp, y, p, t, u);
    vt[x] = t;
    vt[p] = t;
    vt[w] = t;
    vt[y] = u;
  }

  // Keeps the triangles with new_id[t] != invalid_index (nothing links to the others), moved to
  // new_id[t] < count in increasing order; adjacency and vt follow. O(T + n). The renumbering of
  // A and vt is element-wise, so parallel; only the moves (new_id[t] <= t, in increasing t, as an
  // in-place compaction must) are sequential, and skip the kept prefix (the parallel rounds keep
  // every triangle before their slot ranges where it is).
  void compact(const std::vector<index_t>& new_id, index_t count) {
    constexpr std::size_t kGrain = 16384;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, T.size(), kGrain), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t t = r.begin(); t < r.end(); ++t) {
        if (new_id[t] == invalid_index) continue;
        for (index_t& u : A[t]) u = u == invalid_index ? invalid_index : new_id[u];
      }
    });
    std::size_t t = 0;
    while (t < T.size() && new_id[t] == t) ++t;
    for (; t < T.size(); ++t) {
      if (new_id[t] == invalid_index) continue;
      T[new_id[t]] = T[t];
      A[new_id[t]] = A[t];
    }
    T.resize(count);
    A.resize(count);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, vt.size(), kGrain), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t v = r.begin(); v < r.end(); ++v)
        if (vt[v] != invalid_index) vt[v] = new_id[vt[v]];
    });
  }

  // has_edge(p, w) for the vertex p being legalised, from p's link. Its flips replace edges
  // opposite p (neither end is p) and add the apex w across them to p's link, and p's star is one
  // fan from its insertion on (the split's three or four triangles, an attachment's triangle and
  // its ears), which has_edge's rotation covers whole - so the link, once known, only grows by
  // those w, and the answer is has_edge's. (The rotation for every flip was 12% of the stage's
  // instructions.) A split_triangle sets the link; otherwise the first query collects it by the
  // same rotation. Larger stars than has_edge's guard allows fall back to it.
  std::vector<index_t> link_;
  index_t link_of = invalid_index;  // vertex whose whole link link_ holds
  index_t legal_p = invalid_index;  // vertex legalize() is working on
  bool link_has(index_t p, index_t w) {
    if (link_of != p && !collect_link(p)) return has_edge(p, w);
    return std::find(link_.begin(), link_.end(), w) != link_.end();
  }
  // link_ = the link of a by has_edge's rotation (duplicates kept); false (link_ unset) where the
  // rotation would not end within its guard.
  bool collect_link(index_t a) {
    link_.clear();
    link_of = invalid_index;
    const index_t t0 = vt[a];
    if (t0 == invalid_index) return false;
    const int ka0 = slot_of_vertex(T[t0], a);
    for (int dir = 0; dir < 2; ++dir) {
      index_t t = t0;
      int k = ka0;
      index_t q = T[t][dir == 0 ? next3(ka0) : prev3(ka0)];
      bool ended = false;
      for (std::size_t guard = 0; guard < 4096 && !ended; ++guard) {
        const index_t n1 = T[t][next3(k)], n2 = T[t][prev3(k)];
        link_.push_back(n1);
        link_.push_back(n2);
        const int e = q == n1 ? k : prev3(k);
        const index_t u = A[t][e];
        if (u == invalid_index) {
          ended = true;
          break;
        }
        if (u == t0) {  // closed fan: all of it seen
          link_of = a;
          return true;
        }
        const int ku = slot_of_vertex(T[u], a);
        const index_t r1 = T[u][next3(ku)], r2 = T[u][prev3(ku)];
        q = r1 == q ? r2 : r1;
        t = u;
        k = ku;
      }
      if (!ended) return false;
    }
    link_of = a;
    return true;
  }

  // Lawson legalisation around the new vertex p: stack of triangles whose edge opposite p is checked.
  void legalize(index_t p, std::vector<index_t>& stack) {
    legal_p = p;
    legalize_loop(p, stack);
    legal_p = invalid_index;
    link_of = invalid_index;
  }
  void legalize_loop(index_t p, std::vector<index_t>& stack) {
    while (!stack.empty()) {
      const index_t t = stack.back();
      stack.pop_back();
      const int kp = slot_of_vertex(T[t], p);
      if (kp < 0) continue;
      const int k = next3(kp);  // edge opposite p
      index_t u = invalid_index;
      if (try_flip(t, k, u)) {
        stack.push_back(t);
        stack.push_back(u);
      }
    }
  }

  // visit(t, part) for every triangle t, in parallel over fixed chunks of triangles, each chunk
  // filling its own Part; the parts come back in chunk order, so lists they hold concatenate to
  // (t, k) order for any schedule. visit must only read the mesh.
  template <class Part, class Visit>
  std::vector<Part> scan_triangles(const Visit& visit) const {
    constexpr std::size_t kChunk = 16384;
    std::vector<Part> part((T.size() + kChunk - 1) / kChunk);
    tbb::parallel_for(std::size_t{0}, part.size(), [&](std::size_t c) {
      const std::size_t end = std::min(T.size(), (c + 1) * kChunk);
      for (std::size_t t = c * kChunk; t < end; ++t) visit(static_cast<index_t>(t), part[c]);
    });
    return part;
  }
  using EdgeList = std::vector<std::pair<index_t, int>>;
  // The lists get(part) of all parts, one after the other.
  template <class Part, class Get>
  static EdgeList concatenated(const std::vector<Part>& parts, const Get& get) {
    std::size_t size = 0;
    for (const Part& p : parts) size += get(p).size();
    EdgeList out;
    out.reserve(size);
    for (const Part& p : parts) out.insert(out.end(), get(p).begin(), get(p).end());
    return out;
  }

  // Edge slots (t, k) for which keep(t, k) holds, in (t, k) order (keep must only read).
  template <class Keep>
  EdgeList edges_where(const Keep& keep) const {
    const std::vector<EdgeList> parts = scan_triangles<EdgeList>([&](index_t t, EdgeList& out) {
      for (int k = 0; k < 3; ++k)
        if (keep(t, k)) out.emplace_back(t, k);
    });
    return concatenated(parts, [](const EdgeList& v) -> const EdgeList& { return v; });
  }
  // Interior edges (t, k) with A[t][k] > t (each once) for which keep(t, k) holds, as edges_where.
  template <class Keep>
  EdgeList interior_edges_where(const Keep& keep) const {
    return edges_where([&](index_t t, int k) { return A[t][k] != invalid_index && A[t][k] > t && keep(t, k); });
  }

  // What the three passes after the insertions test an interior edge (t, k), u = A[t][k], for:
  // Delaunay-pass candidate (fails the Delaunay test, or lies on a seam, whose move try_flip makes
  // first), long edge (not a graph edge: repair_long_edges) and fold (its triangles, consistently
  // oriented across it, face opposite ways: unfold_edges). Reads T[t], A[t][k] and T[u] only.
  static constexpr unsigned kDelaunayCandidate = 1, kLongEdge = 2, kFolded = 4;
  unsigned classify_edge(index_t t, int k, const CsrGraph* graph) const { return classify_edge(t, k, graph, normal(t)); }
  unsigned classify_edge(index_t t, int k, const CsrGraph* graph, const Vec3& normal_t) const {
    const index_t u = A[t][k];
    const index_t x = T[t][k], y = T[t][next3(k)], p = T[t][prev3(k)];
    unsigned bits = graph != nullptr && !is_graph_edge(*graph, x, y) ? kLongEdge : 0u;
    const int ku = slot_of_edge(u, x, y);
    if (ku < 0 || T[u][ku] == x) return bits | kDelaunayCandidate;
    const index_t w = T[u][prev3(ku)];
    if (w == p) return bits | kDelaunayCandidate;
    if (fails_delaunay(p, x, y, w)) bits |= kDelaunayCandidate;
    if (normal_t.dot(normal(u)) < 0) bits |= kFolded;
    return bits;
  }

  // Every interior edge in (t, k) order, flipped while not locally Delaunay. Only the edges that
  // fail the Delaunay test (or lie on a seam) are queued: an edge that passes can only start to
  // fail through a flip of its quad, which queues it again. (Queueing all of them differs only
  // where a refusal for an existing edge (p, w) is lifted by a later flip elsewhere; the same flip
  // count was measured on a 1e6-point torus.) The scan is parallel.
  void global_pass() {
    global_pass(interior_edges_where([&](index_t t, int k) { return (classify_edge(t, k, nullptr) & kDelaunayCandidate) != 0; }));
  }
  void global_pass(std::vector<std::pair<index_t, int>> queue) {
    std::reverse(queue.begin(), queue.end());  // pop_back takes the lowest triangle first
    flip_queue(queue);
  }

  // The queues of the three passes after the insertions (global_pass, repair_long_edges,
  // unfold_edges), from one parallel scan of the interior edges instead of one scan each: the
  // scans were 0.23 s of the stage's 1 s at 1e6 points (2 threads), and most of their cost is
  // reaching T[u] and the points, shared here (perf, torus 1e6, 2 threads: 888 samples in the three
  // scans -> 561 in this one, at 2 kHz per thread). A pass's flips change the later passes' tests
  // only on edges of the triangles they touch, which track_changes() records; refreshed_queue()
  // then gives exactly what a new scan would, in the same order (checked against a new scan on the
  // 31 scans and 4 holed samples, where the passes flip up to 12 000 triangles: all equal).
  struct EndQueues {
    EdgeList delaunay, long_edges, folds;
  };
  EndQueues end_queues(const CsrGraph& graph, bool delaunay, bool with_normals) const {
    const unsigned want = (delaunay ? kDelaunayCandidate : 0u) | (with_normals ? kLongEdge | kFolded : 0u);
    const CsrGraph* rows = with_normals ? &graph : nullptr;
    const std::vector<EndQueues> part = scan_triangles<EndQueues>([&](index_t t, EndQueues& q) {
      const Vec3 nt = normal(t);
      for (int k = 0; k < 3; ++k) {
        if (A[t][k] == invalid_index || A[t][k] <= t) continue;
        const unsigned bits = classify_edge(t, k, rows, nt) & want;
        if (bits & kDelaunayCandidate) q.delaunay.emplace_back(t, k);
        if (bits & kLongEdge) q.long_edges.emplace_back(t, k);
        if (bits & kFolded) q.folds.emplace_back(t, k);
      }
    });
    return {concatenated(part, [](const EndQueues& q) -> const EdgeList& { return q.delaunay; }),
            concatenated(part, [](const EndQueues& q) -> const EdgeList& { return q.long_edges; }),
            concatenated(part, [](const EndQueues& q) -> const EdgeList& { return q.folds; })};
  }
  // From now on, record every triangle whose T or A a flip or a seam move changes.
  void track_changes() {
    changed_.assign(T.size(), 0);
    changed_log_.clear();
  }
  void note_changed(index_t t) {
    if (t < changed_.size() && !changed_[t]) {
      changed_[t] = 1;
      changed_log_.push_back(t);
    }
  }
  // `queue`, the edges with one of `bits` at the time track_changes() was called, as a scan of the
  // mesh now would give it: the edges whose triangles both kept their T and A are still right (the
  // test reads nothing else), those of a changed triangle are tested again. O(|queue| + changed).
  std::vector<std::pair<index_t, int>> refreshed_queue(const std::vector<std::pair<index_t, int>>& queue, unsigned bits,
                                                       const CsrGraph& graph) const {
    std::vector<std::pair<index_t, int>> kept, again;
    kept.reserve(queue.size());
    for (const auto& [t, k] : queue)
      if (!changed_[t] && !changed_[A[t][k]]) kept.emplace_back(t, k);
    for (const index_t c : changed_log_)
      for (int k = 0; k < 3; ++k) {
        const index_t u = A[c][k];
        if (u == invalid_index) continue;
        if (u > c) {
          if (classify_edge(c, k, &graph) & bits) again.emplace_back(c, k);
        } else if (!changed_[u]) {  // the edge is u's, and u has not been tested again itself
          for (int j = 0; j < 3; ++j)
            if (A[u][j] == c && (classify_edge(u, j, &graph) & bits)) again.emplace_back(u, j);
        }
      }
    std::sort(again.begin(), again.end());
    again.erase(std::unique(again.begin(), again.end()), again.end());
    std::vector<std::pair<index_t, int>> out(kept.size() + again.size());
    std::merge(kept.begin(), kept.end(), again.begin(), again.end(), out.begin());
    return out;
  }

  // Lawson flips from a queue of (triangle, slot) edges, popped from the back; each flip queues
  // the quad's edges.
  void flip_queue(std::vector<std::pair<index_t, int>>& queue) {
    while (!queue.empty()) {
      const auto [t, k] = queue.back();
      queue.pop_back();
      index_t u = invalid_index;
      if (try_flip(t, k, u)) {
        for (int e = 0; e < 3; ++e) {
          queue.emplace_back(t, e);
          queue.emplace_back(u, e);
        }
      }
    }
  }

  // Whether the quad (x, y, p) | (y, x, w) may trade (x, y) for (p, w) by the PCA normals alone:
  // the quad is convex in the plane normal to their (sign-aligned) sum, so the two new triangles
  // cannot overlap, and each new triangle is within 60 degrees of the normals of its vertices.
  template <class Normal>
  bool tangent_flip_ok(index_t x, index_t y, index_t p, index_t w, const Normal& nrm) const {
    Vec3 n = nrm(x);
    for (const index_t v : {y, p, w}) n += nrm(v).dot(n) < 0 ? -nrm(v) : nrm(v);
    if (!(n.norm() > 0)) return false;
    n.normalize();
    // Convex quad in the plane normal to n: x, y on opposite sides of p-w and p, w of x-y.
    auto side = [&](index_t a, index_t b, index_t c) { return (P[b] - P[a]).cross(P[c] - P[a]).dot(n); };
    if (!(side(p, w, x) * side(p, w, y) < 0) || !(side(x, y, p) * side(x, y, w) < 0)) return false;
    return new_triangles_follow_normals(x, y, p, w, nrm);
  }
  // Each of the flip's new triangles (p, x, w) and (w, y, p) within 60 degrees of the PCA normals
  // of its vertices.
  template <class Normal>
  bool new_triangles_follow_normals(index_t x, index_t y, index_t p, index_t w, const Normal& nrm) const {
    for (const Triangle& tr : {Triangle{p, x, w}, Triangle{w, y, p}}) {
      const Vec3 tn = (P[tr[1]] - P[tr[0]]).cross(P[tr[2]] - P[tr[0]]);
      const double len = tn.norm();
      if (!(len > 0)) return false;
      for (const index_t v : tr)
        if (!(std::fabs(tn.dot(nrm(v))) >= 0.5 * len * nrm(v).norm())) return false;
    }
    return true;
  }

  // The fold's flip: its apexes p, w lie on one side of (x, y) (that is the fold), so the quad is
  // not convex across (x, y); the flip is taken when x, y lie on opposite sides of (p, w) in the
  // tangent plane of the PCA normals (the new triangles cannot overlap each other), the new
  // triangles face the same way as each other and as the quad's outer neighbours (the sheet is
  // one-sided again around the quad), and follow the PCA normals of their vertices.
  template <class Normal>
  bool unfold_ok(index_t t, int k, index_t u, int ku, const Normal& nrm) const {
    const index_t x = T[t][k], y = T[t][(k + 1) % 3], p = T[t][(k + 2) % 3], w = T[u][(ku + 2) % 3];
    Vec3 n = nrm(x);
    for (const index_t v : {y, p, w}) n += nrm(v).dot(n) < 0 ? -nrm(v) : nrm(v);
    if (!(n.norm() > 0)) return false;
    auto side = [&](index_t a, index_t b, index_t c) { return (P[b] - P[a]).cross(P[c] - P[a]).dot(n); };
    if (!(side(p, w, x) * side(p, w, y) < 0)) return false;
    const Vec3 n1 = cross3(P[x] - P[p], P[w] - P[p]);  // (p, x, w): takes the outer edges (p, x), (x, w)
    const Vec3 n2 = cross3(P[y] - P[w], P[p] - P[w]);  // (w, y, p): takes (w, y), (y, p)
    if (!(n1.dot(n2) > 0)) return false;
    const index_t outer1[2] = {A[t][(k + 2) % 3], A[u][(ku + 1) % 3]};
    const index_t outer2[2] = {A[u][(ku + 2) % 3], A[t][(k + 1) % 3]};
    for (const index_t o : outer1)
      if (o != invalid_index && !(normal(o).dot(n1) > 0)) return false;
    for (const index_t o : outer2)
      if (o != invalid_index && !(normal(o).dot(n2) > 0)) return false;
    return new_triangles_follow_normals(x, y, p, w, nrm);
  }

  // Folds left after the flips and repairs: an interior edge whose two triangles (consistently
  // oriented across it) face opposite ways, a flap turned over onto its neighbour. Measured
  // 2026-12-21, 20 000-point blue-noise samples, seeds 1 / 2 (evaluator's folded_faces): disk 1 / 4,
  // annulus 2 / 2, hemisphere 2 / 1, open cylinder 3 / 0, saddle 5 / 4 of ~39 500 triangles, all
  // within ~3 spacings of the boundary; e.g. on the disk a boundary point 1.1 spacings inside the
  // rim is the apex of a triangle over the long side (2.3 spacings) of its inner neighbour. Where
  // trading the edge for the quad's other diagonal passes unfold_ok, both triangles face the same
  // way again (the rest, boundary triangles folded over both inner neighbours, the peel takes).
  // Each flip removes the fold at its edge; the quad's other edges are checked again. `queue`: the
  // folded edges in (t, k) order (end_queues). O(f) for f folded edges.
  std::size_t unfold_edges(std::span<const float> normals, std::vector<std::pair<index_t, int>> queue) {
    if (normals.size() != 3 * P.size()) return 0;
    auto nrm = [&](index_t v) { return Vec3(normals[3 * v], normals[3 * v + 1], normals[3 * v + 2]); };
    return flip_worklist(std::move(queue), [&](index_t t, int k, index_t u) {
      const index_t x = T[t][k], y = T[t][next3(k)];
      const int ku = slot_of_edge(u, x, y);
      if (ku < 0 || T[u][ku] == x) return false;  // orientation seam: leave it
      const index_t p = T[t][prev3(k)], w = T[u][prev3(ku)];
      if (w == p || !(normal(t).dot(normal(u)) < 0) || has_edge(p, w) || !unfold_ok(t, k, u, ku, nrm)) return false;
      apply_flip(t, k, u, ku);
      return true;
    });
  }

  // Works through a queue of interior edges (t, k): flip(t, k, u), u = A[t][k], flips the edge when
  // it qualifies and says so; each flip queues the new quad's edges, which may qualify now.
  // Returns the flips.
  template <class Flip>
  std::size_t flip_worklist(std::vector<std::pair<index_t, int>> queue, const Flip& flip) {
    std::size_t flips = 0;
    for (std::size_t q = 0; q < queue.size(); ++q) {
      const auto [t, k] = queue[q];
      const index_t u = A[t][k];
      if (u == invalid_index || !flip(t, k, u)) continue;
      ++flips;
      for (int e = 0; e < 3; ++e) {
        queue.emplace_back(t, e);
        queue.emplace_back(u, e);
      }
    }
    return flips;
  }

  // Repair of edges longer than the neighbourhood graph's reach. Every edge of a correct mesh
  // joins two points of one sampling ball, so it is a graph edge; the insertions leave a few that
  // are not, in slivers of nearly collinear points along a curved boundary, where the intrinsic
  // flip's fold test (made with the slivers' own, unreliable, normals) refuses to flip. Here an
  // interior non-graph edge (x, y) of the quad (x, y, p) | (y, x, w) is replaced by (p, w) when
  // that is a graph edge and the quad is convex in the tangent plane of the points' PCA normals
  // (so the two new triangles cannot overlap), with both new triangles within 60 degrees of the
  // normals of their vertices. Each flip removes one non-graph edge, so the pass ends. O(b) for b
  // non-graph edges (their count, not n).
  std::size_t repair_long_edges(const CsrGraph& graph, std::span<const float> normals,
                                std::vector<std::pair<index_t, int>> queue) {
    if (normals.size() != 3 * P.size()) return 0;
    auto is_edge = [&](index_t a, index_t b) { return is_graph_edge(graph, a, b); };
    auto nrm = [&](index_t v) { return Vec3(normals[3 * v], normals[3 * v + 1], normals[3 * v + 2]); };
    return flip_worklist(std::move(queue), [&](index_t t, int k, index_t u) {
      const index_t x = T[t][k], y = T[t][(k + 1) % 3], p = T[t][(k + 2) % 3];
      if (is_edge(x, y)) return false;
      const int ku = slot_of_edge(u, x, y);
      if (ku < 0 || T[u][ku] == x) return false;  // orientation seam: leave it
      const index_t w = T[u][(ku + 2) % 3];
      if (w == p || !is_edge(p, w) || has_edge(p, w) || !tangent_flip_ok(x, y, p, w, nrm)) return false;
      apply_flip(t, k, u, ku);
      return true;
    });
  }

  // Boundary carving after the insertions. Attachments and splits near the boundary leave two
  // kinds of wrong boundary triangles: chords across a concave stretch of the boundary (the
  // annulus' inner circle: the chord lies in the hole, the boundary samples sit inside its fan),
  // and slivers folded against the boundary. Both have a boundary edge that is either long - more
  // than kPeelLength times the mean interior edge length at its ends - or the long side of a
  // sliver whose apex angle exceeds `peel_angle`. (The graph's reach c·max φ is no test here: φ is
  // cut near the boundary, and true boundary edges are often longer than it.) Such a triangle is
  // removed, which makes its apex a boundary vertex and exposes its two other edges, tested in
  // turn. The apex must be an interior vertex (else its link would split: a pinch) and the
  // triangle must have exactly one boundary edge (else a vertex could lose its last triangle), so
  // a peel keeps the mesh manifold, every vertex used, χ and the boundary loops unchanged
  // (V same, E - 1, F - 1). Longest boundary edge first, ties by triangle and slot:
  // deterministic. O(B log B) for B candidate edges.
  std::vector<std::uint8_t> alive;
  std::vector<std::uint8_t> changed_;  // per triangle, since track_changes(); empty: not tracking
  std::vector<index_t> changed_log_;   // the changed triangles, each once
  // Mean length of v's interior edges (infinity without any), summed over the half-edges at v in
  // (t, k) order - the order of a pass over all triangles, so the bits are those of that pass.
  // Valid while no triangle of v's star has been peeled: then v's spokes keep their adjacency.
  // v's star is its fan from vt[v] (a manifold vertex), its triangles sorted; a fan that does not
  // close (v on the boundary, or the guard) is scanned over all triangles instead. O(star).
  double interior_edge_scale(index_t v, std::vector<std::pair<index_t, int>>& half) const {
    half.clear();
    const index_t t0 = vt[v];
    bool closed = false;
    if (t0 != invalid_index) {
      // Orientation-free rotation (as has_edge's): leave each triangle by its edge (v, q) other
      // than the one it was entered by.
      index_t t = t0;
      int kv = slot_of_vertex(T[t0], v);
      index_t q = kv < 0 ? invalid_index : T[t0][next3(kv)];
      for (std::size_t guard = 0; guard < 4096 && kv >= 0; ++guard) {
        half.emplace_back(t, kv);         // edge (v, next)
        half.emplace_back(t, prev3(kv));  // edge (prev, v)
        const int e = T[t][next3(kv)] == q ? kv : prev3(kv);
        const index_t u = A[t][e];
        if (u == invalid_index) break;
        if (u == t0) {
          closed = true;
          break;
        }
        const int ku = slot_of_vertex(T[u], v);
        if (ku < 0) break;
        const index_t r1 = T[u][next3(ku)], r2 = T[u][prev3(ku)];
        q = r1 == q ? r2 : r1;
        t = u;
        kv = ku;
      }
    }
    if (!closed) {
      half.clear();
      for (std::size_t t = 0; t < T.size(); ++t)
        for (int k = 0; k < 3; ++k)
          if (T[t][k] == v || T[t][next3(k)] == v) half.emplace_back(static_cast<index_t>(t), k);
    } else {
      std::sort(half.begin(), half.end());
    }
    double sum = 0.0;
    std::uint32_t cnt = 0;
    for (const auto& [t, k] : half) {
      if (A[t][k] == invalid_index) continue;
      sum += (P[T[t][k]] - P[T[t][next3(k)]]).norm();
      ++cnt;
    }
    return cnt ? sum / cnt : std::numeric_limits<double>::infinity();
  }
  // Whether t and its neighbour u across edge (a, b), consistently oriented there (not a seam),
  // face opposite ways: one is folded over the other.
  bool faces_against(index_t t, index_t u, index_t a, index_t b) const {
    const int ku = slot_of_edge(u, a, b);
    return ku >= 0 && T[u][ku] != a && normal(t).dot(normal(u)) < 0;
  }

  std::size_t peel(double peel_cos) {
    // The boundary edges first (a parallel scan): a closed mesh has nothing to peel, and only the
    // scale of boundary vertices is ever read (an interior apex gets its own when it joins the
    // boundary), so the per-vertex pass over every edge with its square roots (sequential: 4% of
    // the stage's instructions on a closed 2e5 torus) is not made.
    std::vector<std::pair<index_t, int>> open = edges_where([&](index_t t, int k) { return A[t][k] == invalid_index; });
    if (open.empty()) return 0;
    alive.assign(T.size(), 1);
    std::vector<std::uint8_t> on_boundary(P.size(), 0);
    for (const auto& [t, k] : open) on_boundary[T[t][k]] = on_boundary[T[t][next3(k)]] = 1;
    // Local scale: mean length of each boundary vertex's interior edges (boundary chords
    // excluded), in the same (t, k) order as one pass over all edges.
    constexpr double kPeelLength = 2.0;
    std::vector<double> scale(P.size(), std::numeric_limits<double>::infinity());
    {
      std::vector<double> sum(P.size(), 0.0);
      std::vector<std::uint32_t> cnt(P.size(), 0);
      for (std::size_t t = 0; t < T.size(); ++t)
        for (int k = 0; k < 3; ++k) {
          const index_t a = T[t][k], b = T[t][next3(k)];
          if (A[t][k] == invalid_index || !(on_boundary[a] | on_boundary[b])) continue;
          const double l = (P[a] - P[b]).norm();
          sum[a] += l, sum[b] += l, ++cnt[a], ++cnt[b];
        }
      for (std::size_t v = 0; v < P.size(); ++v)
        if (on_boundary[v] && cnt[v]) scale[v] = sum[v] / cnt[v];
    }
    std::vector<std::pair<index_t, int>> half;  // interior_edge_scale's scratch
    struct Cand {
      double len2;
      index_t t;
      int k;
      bool operator<(const Cand& o) const { return std::tie(len2, o.t, o.k) < std::tie(o.len2, t, k); }
    };
    std::vector<Cand> heap;
    auto consider = [&](index_t t, int k) {
      const index_t x = T[t][k], y = T[t][(k + 1) % 3];
      heap.push_back({(P[x] - P[y]).squaredNorm(), t, k});
      std::push_heap(heap.begin(), heap.end());
    };
    for (const auto& [t, k] : open) consider(t, k);
    std::size_t peeled = 0;
    while (!heap.empty()) {
      std::pop_heap(heap.begin(), heap.end());
      const Cand c = heap.back();
      heap.pop_back();
      const index_t t = c.t;
      const int k = c.k;
      if (!alive[t] || A[t][k] != invalid_index) continue;
      if (A[t][(k + 1) % 3] == invalid_index || A[t][(k + 2) % 3] == invalid_index) continue;
      const index_t x = T[t][k], y = T[t][(k + 1) % 3], z = T[t][(k + 2) % 3];
      if (on_boundary[z]) continue;
      const Vec3 ex = P[x] - P[z], ey = P[y] - P[z];
      const double cos_z = ex.dot(ey) / std::sqrt(ex.squaredNorm() * ey.squaredNorm());
      const double lim = kPeelLength * std::max(scale[x], scale[y]);
      const bool too_long = c.len2 > lim * lim;
      const index_t uyz = A[t][(k + 1) % 3], uzx = A[t][(k + 2) % 3];
      // A flap folded back over both its inner neighbours (measured: 4 such on a 20 000-point
      // blue-noise disk, seed 2, 1-2 spacings in from the rim, of about a spacing squared each):
      // it covers mesh that is there already, so it goes too.
      const bool folded = faces_against(t, uyz, y, z) && faces_against(t, uzx, z, x);
      if (!too_long && !(cos_z < peel_cos) && !folded) continue;
      // z joins the boundary: its scale from its star as it was (none of it peeled yet, else z
      // would be on the boundary already).
      scale[z] = interior_edge_scale(z, half);
      // Remove t: its neighbours across (y, z) and (z, x) get a boundary edge there.
      relink(uyz, y, z, t, invalid_index);
      relink(uzx, z, x, t, invalid_index);
      alive[t] = 0;
      A[t] = {invalid_index, invalid_index, invalid_index};
      vt[x] = uzx;
      vt[y] = uyz;
      vt[z] = uyz;
      on_boundary[z] = 1;
      ++peeled;
      consider(uyz, slot_of_edge(uyz, y, z));
      consider(uzx, slot_of_edge(uzx, z, x));
    }
    return peeled;
  }

  // Boundary edge slot k of t = (x, y, c) measured in t's plane: the edge vector e, the in-plane
  // direction out of the mesh (away from c). refine_boundary and boundary_edge_to_split both ask
  // whether a front point should split the edge.
  struct EdgeFrame {
    index_t x = 0, y = 0, c = 0;
    Vec3 px, e, out, nt;
    double len = 0, out_len = 0;
    // q projects onto the middle 60% of the edge, lies beyond it by less than half its length, or
    // (flagged by the φ stage) inside it by less than a quarter, and is not far off t's plane (by
    // more than half the edge); `beyond`: its signed distance out of the edge.
    bool takes(const Vec3& q, bool flagged, double& beyond) const {
      constexpr double kMiddle = 0.2, kInside = 0.25;
      const Vec3 dv = q - px;
      const double s = dv.dot(e) / (len * len);
      beyond = dv.dot(out) / out_len;
      return s > kMiddle && s < 1 - kMiddle && beyond < 0.5 * len && (beyond > 0 || (flagged && beyond > -kInside * len)) &&
             std::fabs(dv.dot(nt)) <= 0.5 * len * nt.norm();
    }
  };
  bool edge_frame(index_t t, int k, EdgeFrame& f) const {
    f.x = T[t][k], f.y = T[t][(k + 1) % 3], f.c = T[t][(k + 2) % 3];
    f.px = P[f.x];
    f.e = P[f.y] - f.px;
    f.nt = normal(t);
    f.out = f.e.cross(f.nt);
    if (f.out.dot(P[f.c] - f.px) > 0) f.out = -f.out;
    f.len = f.e.norm(), f.out_len = f.out.norm();
    return f.len > 0 && f.out_len > 0;
  }

  // Boundary refinement before the insertions. A boundary edge (x, y) of the site mesh is a chord
  // of the surface's boundary, often 10-20 spacings long; inserted later, the points beyond it
  // attach one by one and leave the chord inside a stack of slivers that lies off a curved
  // surface and that no flip removes (measured: open cylinder, Möbius and hemisphere rims, 0.7-2.7
  // spacings mesh -> surface). While the site triangles are still fat, each boundary edge is split
  // from outside by the unplaced point of the Voronoi regions at its ends (the regions of the
  // ends' owners and of their graph neighbours' owners) that lies farthest beyond it over its
  // middle part (or, with the φ stage's flags, a flagged point just inside it: on a
  // curved rim the front's points lie off the chord's plane, not beyond it in that plane):
  // t = (x, y, c) becomes (x, v, c), (v, y, c) and v joins the boundary - the local hull of the
  // front, as in quickhull. The two halves are refined in turn, so the boundary chain follows the
  // sample's front before the interior is filled. A candidate is refused where the new triangles
  // would turn against t or the PCA normals. (A free-angle test at x and y, as attach() has, is
  // sound in principle but measured worse: folded faces on the six boundary fixtures 2-9 -> 3-10
  // per 20k points, since the refused points attach later, one by one.) The regions of the
  // neighbours count because where the site mesh stops well short of the rim the points beyond a
  // chord belong to sites without triangles there (hemisphere, seed 2: with the owners' regions
  // only, a 14.6-spacing chord 10 spacings inside the rim was left, and the points beyond it
  // attached one by one into a flap folded over the mesh, 0.28 spacing off the surface).
  // Candidates in coordinate order, edges in triangle order: deterministic and independent of the
  // input order. O(B · g · R) for B boundary edges, g graph neighbours and R points per region.
  std::size_t refine_boundary(std::span<const index_t> owner, std::span<const std::uint8_t> flagged, const CsrGraph& graph) {
    const std::size_t n = P.size();
    std::vector<std::pair<index_t, int>> work;
    for (std::size_t t = 0; t < T.size(); ++t)
      for (int k = 0; k < 3; ++k)
        if (A[t][k] == invalid_index) work.emplace_back(static_cast<index_t>(t), k);
    std::reverse(work.begin(), work.end());  // popped from the back: triangle order
    if (work.empty()) return 0;  // closed: the region lists below (two passes over n) are not needed
    // Voronoi regions as CSR: region_start[s] .. region_start[s + 1] in region_points.
    std::vector<index_t> region_start(n + 1, 0), region_points;
    for (std::size_t v = 0; v < n; ++v)
      if (owner[v] < n) ++region_start[owner[v] + 1];
    for (std::size_t s = 0; s < n; ++s) region_start[s + 1] += region_start[s];
    region_points.resize(region_start[n]);
    {
      std::vector<index_t> fill(region_start.begin(), region_start.end() - 1);
      for (std::size_t v = 0; v < n; ++v)
        if (owner[v] < n) region_points[fill[owner[v]]++] = static_cast<index_t>(v);
    }
    auto coord_less = [&](index_t a, index_t b) {
      for (int c = 0; c < 3; ++c)
        if (P[a][c] != P[b][c]) return P[a][c] < P[b][c];
      return a < b;
    };
    std::size_t splits = 0;
    std::vector<index_t> sites;  // the regions searched for one edge (reused)
    while (!work.empty()) {
      const auto [t, k] = work.back();
      work.pop_back();
      if (A[t][k] != invalid_index) continue;
      EdgeFrame f;
      if (!edge_frame(t, k, f)) continue;
      const index_t x = f.x, y = f.y, c = f.c;
      const Vec3& nt = f.nt;
      index_t best = invalid_index;
      double best_off = std::numeric_limits<double>::infinity();
      sites.clear();
      sites.push_back(owner[x]);
      sites.push_back(owner[y]);
      for (const index_t end : {x, y})
        for (const index_t q : graph.neighbours_of(end)) sites.push_back(owner[q]);
      std::sort(sites.begin(), sites.end());
      sites.erase(std::unique(sites.begin(), sites.end()), sites.end());
      for (const index_t site : sites) {
        if (site >= n) continue;
        for (index_t i = region_start[site]; i < region_start[site + 1]; ++i) {
          const index_t v = region_points[i];
          if (vt[v] != invalid_index) continue;
          double beyond = 0;
          if (!f.takes(P[v], !flagged.empty() && flagged[v], beyond)) continue;
          const double off = -beyond;
          if (off < best_off || (off == best_off && coord_less(v, best))) best_off = off, best = v;
        }
      }
      if (best == invalid_index) continue;
      bool ok = true;
      for (const Triangle& tr : {Triangle{x, best, c}, Triangle{best, y, c}}) {
        const Vec3 tn = (P[tr[1]] - P[tr[0]]).cross(P[tr[2]] - P[tr[0]]);
        const double l = tn.norm();
        ok = ok && l > 0 && tn.dot(nt) > 0.5 * l * nt.norm();
        if (has_pca())
          for (const index_t v : tr) ok = ok && std::fabs(tn.dot(pca(v))) >= 0.5 * l * pca(v).norm();
      }
      if (!ok) continue;
      const index_t t1 = split_side(t, k, best);
      ++splits;
      // split_side renumbers t's slots: t = (x, v, c), t1 = (v, y, c). t's other boundary edges,
      // (c, x) and (y, c), are queued again under their new slots (stale entries are harmless:
      // any boundary edge may be refined).
      if (A[t][2] == invalid_index) work.emplace_back(t, 2);
      if (A[t1][1] == invalid_index) work.emplace_back(t1, 1);
      work.emplace_back(t1, 0);  // (v, y)
      work.emplace_back(t, 0);   // (x, v), refined first
    }
    return splits;
  }

  static bool is_graph_edge(const CsrGraph& graph, index_t a, index_t b) {
    const auto row = graph.neighbours_of(a);
    return std::binary_search(row.begin(), row.end(), b);
  }

  // refine_boundary's split during the insertions, for the points it did not take: the boundary
  // edge of t that p should split - t = (x, y, c) becomes (x, p, c), (p, y, c) and the chord
  // (x, y) goes - rather than leave in place: p projects onto its middle part and lies beyond it
  // by less than half its length (only the edge the walk left t by, `only`), or, if the φ stage
  // flagged p, just inside it (any boundary edge of t, `only` < 0: on a curved rim the front's
  // points fall inside the chord in t's plane, and split into t they leave the chord in a sliver
  // that no flip removes). -1 if none. t is often a sliver here already, so its own normal says
  // nothing: given the PCA normals, the new triangles must agree with them and face the same way
  // at their shared vertices p and c.
  // (Measured, 20k blue noise, seeds 1 / 2, over the wider refine_boundary and the graph-edge
  // rule of attach(): folded faces disk 4 / 4 -> 1 / 4, annulus 3 / 5 -> 2 / 2, hemisphere
  // 3 / 3 -> 1 / 1, open cylinder 3 / 1 -> 3 / 1, saddle 4 / 5 -> 4 / 4; mesh -> surface max
  // the same within 0.01 spacing.)
  int boundary_edge_to_split(index_t t, index_t p, int only) const {
    const bool flagged = !F.empty() && F[p];
    if (!flagged && only < 0) return -1;
    for (int k = 0; k < 3; ++k) {
      if (A[t][k] != invalid_index || (only >= 0 && k != only)) continue;
      EdgeFrame f;
      double beyond = 0;
      if (!edge_frame(t, k, f) || !f.takes(P[p], flagged, beyond)) continue;
      const index_t x = f.x, y = f.y, c = f.c;
      const Vec3& nt = f.nt;
      const Vec3 n1 = (P[p] - P[x]).cross(P[c] - P[x]), n2 = (P[y] - P[p]).cross(P[c] - P[p]);
      const double l1 = n1.norm(), l2 = n2.norm();
      if (!(l1 > 0 && l2 > 0)) continue;
      bool ok = true;
      if (has_pca()) {
        for (const index_t v : {x, p, c}) ok = ok && std::fabs(n1.dot(pca(v))) >= 0.5 * l1 * pca(v).norm();
        for (const index_t v : {p, y, c}) ok = ok && std::fabs(n2.dot(pca(v))) >= 0.5 * l2 * pca(v).norm();
        for (const index_t v : {p, c}) ok = ok && (n1.dot(pca(v)) > 0) == (n2.dot(pca(v)) > 0);
      } else {
        ok = n1.dot(nt) > 0.5 * l1 * nt.norm() && n2.dot(nt) > 0.5 * l2 * nt.norm();
      }
      if (ok) return k;
    }
    return -1;
  }

  // --- insertion primitives ---
  void split_triangle(index_t t, index_t p, std::vector<index_t>& stack) {
    const index_t a = T[t][0], b = T[t][1], c = T[t][2];
    const index_t n0 = A[t][0], n1 = A[t][1], n2 = A[t][2];
    const index_t t1 = new_triangles(2), t2 = t1 + 1;
    T[t] = {a, b, p};
    A[t] = {n0, t1, t2};
    T[t1] = {b, c, p};
    A[t1] = {n1, t2, t};
    T[t2] = {c, a, p};
    A[t2] = {n2, t, t1};
    relink(n1, b, c, t, t1);
    relink(n2, c, a, t, t2);
    vt[a] = t;
    vt[b] = t;
    vt[c] = t1;
    vt[p] = t;
    stack.insert(stack.end(), {t, t1, t2});
    link_.assign({a, b, c});  // p's star: the three triangles (see link_has)
    link_of = p;
    ++d.triangle_splits;
  }

  // Splits one side (triangle t, edge slot k) into (s0, p, z) [kept in t] and (p, s1, z) [new].
  // Returns the new triangle; the p-edges' outer adjacency (slot 0 of both) is left for the caller.
  index_t split_side(index_t t, int k, index_t p) {
    const index_t s0 = T[t][k], s1 = T[t][(k + 1) % 3], z = T[t][(k + 2) % 3];
    const index_t a_s1z = A[t][(k + 1) % 3], a_zs0 = A[t][(k + 2) % 3];
    const index_t t1 = new_triangles(1);
    T[t] = {s0, p, z};
    A[t] = {invalid_index, t1, a_zs0};
    T[t1] = {p, s1, z};
    A[t1] = {invalid_index, a_s1z, t};
    relink(a_s1z, s1, z, t, t1);
    vt[s0] = t;
    vt[z] = t;
    vt[p] = t;
    vt[s1] = t1;
    return t1;
  }

  void split_edge(index_t t, int k, index_t p, std::vector<index_t>& stack) {
    const index_t x = T[t][k];
    const index_t u = A[t][k];
    const index_t y = T[t][(k + 1) % 3];
    const index_t t1 = split_side(t, k, p);  // t: (x, p, .), t1: (p, y, .)
    stack.insert(stack.end(), {t, t1});
    if (u != invalid_index) {
      const int ku = slot_of_edge(u, x, y);
      const index_t s0 = T[u][ku];
      const index_t u1 = split_side(u, ku, p);  // u: (s0, p, .), u1: (p, s1, .)
      const index_t ux = s0 == x ? u : u1, uy = s0 == x ? u1 : u;
      A[t][0] = ux;
      A[t1][0] = uy;
      A[ux][0] = t;
      A[uy][0] = t1;
      stack.insert(stack.end(), {u, u1});
    }
    ++d.edge_splits;
  }

  static double angle_at(const Vec3& apex, const Vec3& a, const Vec3& b) {
    const Vec3 u = a - apex, v = b - apex;
    return std::atan2(u.cross(v).norm(), u.dot(v));
  }

  // Rotates around v from the boundary edge in slot k of t (v one of its ends) across interior
  // edges to v's other boundary edge (t_end, k_end), summing the angles at v: the part of the
  // full turn 2π the mesh already covers around v. False if the fan does not end (v interior,
  // or the guard trips).
  bool boundary_fan(index_t t, int k, index_t v, double& angle_sum, index_t& t_end, int& k_end) {
    angle_sum = 0;
    if (!own_vertex(v)) {  // another block's vertex: its fan may be changing
      touched_foreign = true;
      return false;
    }
    index_t cur = t;
    index_t came = T[t][k] == v ? T[t][(k + 1) % 3] : T[t][k];
    for (std::size_t guard = 0; guard < 1024; ++guard) {
      const int kv = slot_of_vertex(T[cur], v);
      if (kv < 0) return false;
      const index_t a = T[cur][(kv + 1) % 3], b = T[cur][(kv + 2) % 3];
      angle_sum += angle_at(P[v], P[a], P[b]);
      const index_t leave = a == came ? b : a;
      const int e = slot_of_edge(cur, v, leave);
      const index_t u = A[cur][e];
      if (u == invalid_index) {
        t_end = cur;
        k_end = e;
        return guard > 0 || e != k;
      }
      came = leave;
      cur = u;
    }
    return false;
  }

  // p lies beyond a boundary edge. Candidates: that edge and the two boundary edges on either
  // side of it. A candidate (a, b) of triangle t takes p when p is beyond it in t's plane, the new
  // triangle (b, a, p) does not fold against t (attach_cos), and it fits into the free angle at a
  // and at b: the angles the mesh already covers there plus the new one stay below 2π, else the
  // new triangle would overlap the mesh (the fold-over flaps seen at a curved rim). Among valid
  // candidates the one seen from p under the widest angle wins (the Delaunay-like choice; ties by
  // order). The new edges (p, a) and (p, b) must be neighbourhood-graph edges, as every edge of a
  // correct mesh is: a point far beyond the front, whose neighbours are not in the mesh yet (the
  // site mesh can stop 10 spacings short of a curved rim), would otherwise attach by a spike 10-15
  // spacings long onto a short edge, and the points between attach onto the spike's long sides
  // into a flap folded over the mesh; refused, it waits for a retry round, when its neighbours are
  // in (the last round, allow_fallback, drops the rule). Afterwards a crack left at a or b (free
  // angle below `kEarAngle`) is closed by an ear triangle to the next boundary vertex, when that
  // pair is a neighbourhood-graph edge.
  enum class Attach { ok, refused, foreign };
  Attach attach(index_t t0, int k0, index_t p, std::vector<index_t>& stack, const CsrGraph& graph) {
    constexpr double kTwoPi = 2 * std::numbers::pi, kMargin = 0.05;
    touched_foreign = false;
    std::array<std::pair<index_t, int>, 5> cand{};
    std::size_t nc = 0;
    cand[nc++] = {t0, k0};
    for (int side = 0; side < 2; ++side) {
      index_t t = t0;
      int k = k0;
      index_t v = side == 0 ? T[t0][(k0 + 1) % 3] : T[t0][k0];
      for (int step = 0; step < 2; ++step) {
        double sum = 0;
        index_t te = invalid_index;
        int ke = -1;
        if (!boundary_fan(t, k, v, sum, te, ke)) break;
        t = te;
        k = ke;
        cand[nc++] = {t, k};
        v = T[t][k] == v ? T[t][(k + 1) % 3] : T[t][k];
      }
    }
    for (std::size_t i = 0; i < nc; ++i)
      if (!own(cand[i].first)) return Attach::foreign;
    double best_score = -1;
    index_t bt = invalid_index;
    int bk = -1;
    for (std::size_t i = 0; i < nc; ++i) {
      const auto [t, k] = cand[i];
      bool dup = false;
      for (std::size_t j = 0; j < i; ++j) dup |= cand[j] == cand[i];
      if (dup) continue;
      const index_t a = T[t][k], b = T[t][(k + 1) % 3];
      if (a == p || b == p) continue;
      const Vec3 nt = normal(t);
      if (!(((P[b] - P[a]).cross(P[p] - P[a])).dot(nt) < 0)) continue;  // p not beyond (a, b)
      const Vec3 nn = (P[a] - P[b]).cross(P[p] - P[b]);                  // (b, a, p)
      if (!(nn.norm() > 0)) continue;
      if (!allow_fallback && !(is_graph_edge(graph, p, a) && is_graph_edge(graph, p, b))) continue;
      if (has_pca()) {
        bool ok = true;
        for (const index_t v : {a, b, p}) ok = ok && std::fabs(nn.dot(pca(v))) >= 0.5 * nn.norm() * pca(v).norm();
        if (!ok) continue;
      } else if (nn.dot(nt) < opt_.attach_cos * nn.norm() * nt.norm()) {
        continue;
      }
      double sa = 0, sb = 0;
      index_t te = invalid_index;
      int ke = -1;
      if (!boundary_fan(t, k, a, sa, te, ke) || !boundary_fan(t, k, b, sb, te, ke)) continue;
      if (sa + angle_at(P[a], P[b], P[p]) > kTwoPi - kMargin || sb + angle_at(P[b], P[a], P[p]) > kTwoPi - kMargin) continue;
      const double score = angle_at(P[p], P[a], P[b]);
      if (score > best_score) best_score = score, bt = t, bk = k;
    }
    if (touched_foreign) return Attach::foreign;
    if (bt == invalid_index) {
      if (!allow_fallback) return Attach::refused;
      // No candidate fits the free angles: the mesh folds here already (a coarse site mesh can),
      // and refusing would leave p out for good. Fall back to the edge the walk found.
      const auto [t, k] = cand[0];
      const index_t a = T[t][k], b = T[t][(k + 1) % 3];
      const Vec3 nt = normal(t), nn = (P[a] - P[b]).cross(P[p] - P[b]);
      if (a == p || b == p || !(nn.norm() > 0) || nn.dot(nt) < opt_.attach_cos * nn.norm() * nt.norm()) return Attach::refused;
      bt = t, bk = k;
      ++d.attach_fallbacks;
    }
    const index_t x = T[bt][bk], y = T[bt][(bk + 1) % 3];
    const index_t n = new_triangles(1);
    T[n] = {y, x, p};
    A[n] = {bt, invalid_index, invalid_index};
    A[bt][bk] = n;
    vt[p] = n;
    stack.push_back(n);
    ++d.boundary_attachments;
    close_ear(n, 1, x, stack, graph);  // edge (x, p) of the new triangle, at x
    close_ear(n, 2, y, stack, graph);  // edge (p, y), at y
    return Attach::ok;
  }

  // Boundary edge slot k of triangle t, vertex v one of its ends: if the free angle at v is below
  // kEarAngle, adds the triangle joining the edge's far end and the far end of v's other boundary
  // edge (orientation taken from both neighbours; skipped across a non-orientable seam).
  void close_ear(index_t t, int k, index_t v, std::vector<index_t>& stack, const CsrGraph& graph) {
    constexpr double kEarAngle = std::numbers::pi / 3;
    if (A[t][k] != invalid_index) return;
    double sum = 0;
    index_t te = invalid_index;
    int ke = -1;
    if (!boundary_fan(t, k, v, sum, te, ke) || te == t || !own(te)) return;
    if (2 * std::numbers::pi - sum >= kEarAngle) return;
    const bool out_of_v = T[t][k] == v;  // edge (v -> q) in t
    const index_t q = out_of_v ? T[t][(k + 1) % 3] : T[t][k];
    const bool w_into_v = T[te][(ke + 1) % 3] == v;
    const index_t w = w_into_v ? T[te][ke] : T[te][(ke + 1) % 3];
    if (out_of_v != w_into_v || w == q || !own_vertex(w)) return;  // seam, a triangle hole of 3 edges (leave it), another block
    const auto row = graph.neighbours_of(q);
    if (!std::binary_search(row.begin(), row.end(), w)) return;
    if (has_edge(q, w)) return;
    // t has v -> q, te has w -> v: the ear is (q, v, w) with q -> v, v -> w, w -> q; if the
    // orientations are the other way round, (w, v, q).
    const Triangle ear = out_of_v ? Triangle{q, v, w} : Triangle{w, v, q};
    const Vec3 ne = (P[ear[1]] - P[ear[0]]).cross(P[ear[2]] - P[ear[0]]);
    if (!(ne.norm() > 0)) return;
    if (has_pca()) {
      for (const index_t x : ear)
        if (std::fabs(ne.dot(pca(x))) < 0.5 * ne.norm() * pca(x).norm()) return;
    } else {
      const Vec3 n1 = normal(t), n2 = normal(te);
      if (ne.dot(n1) < 0.5 * ne.norm() * n1.norm() || ne.dot(n2) < 0.5 * ne.norm() * n2.norm()) return;
    }
    const index_t n = new_triangles(1);
    T[n] = ear;
    // Slots: out_of_v: (q,v)=t, (v,w)=te, (w,q)=open; else (w,v)=te, (v,q)=t, (q,w)=open.
    A[n] = out_of_v ? std::array<index_t, 3>{t, te, invalid_index} : std::array<index_t, 3>{te, t, invalid_index};
    A[t][k] = n;
    A[te][ke] = n;
    vt[v] = n;
    stack.push_back(n);
    ++d.ears_closed;
  }

  enum class Located { inside, outside, failed, foreign };
  // Walk from t0 towards p. On success: t and barycentrics (inside) or t and the boundary slot k
  // (outside). A confined worker stops at the first triangle that is not its own.
  Located locate(const Vec3& p, index_t t0, index_t& t_out, std::array<double, 3>& bary, int& k_out) const {
    index_t t = t0, prev = invalid_index;
    for (std::size_t step = 0; step < opt_.max_walk; ++step) {
      if (!own(t)) return Located::foreign;
      const Vec3 &a = P[T[t][0]], &b = P[T[t][1]], &c = P[T[t][2]];
      const Vec3 nrm = cross3(b - a, c - a);
      const double n2 = nrm.squaredNorm();
      if (!(n2 > 0)) return Located::failed;
      bary[0] = cross3(c - b, p - b).dot(nrm) / n2;
      bary[1] = cross3(a - c, p - c).dot(nrm) / n2;
      bary[2] = 1.0 - bary[0] - bary[1];
      // Edge opposite vertex i is slot (i + 1) % 3.
      // The vertices by increasing coordinate: the steps of std::sort's insertion sort on three
      // (stable, strict <: equal coordinates keep the index order), written out.
      int order[3] = {0, 1, 2};
      if (bary[1] < bary[0]) std::swap(order[0], order[1]);
      if (bary[2] < bary[order[0]]) {
        order[2] = order[1], order[1] = order[0], order[0] = 2;
      } else if (bary[2] < bary[order[1]]) {
        order[2] = order[1], order[1] = 2;
      }
      if (bary[order[0]] >= -opt_.on_edge_tolerance) {
        t_out = t;
        return Located::inside;
      }
      index_t next = invalid_index;
      int kb = -1;
      for (int r = 0; r < 3 && bary[order[r]] < -opt_.on_edge_tolerance; ++r) {
        const int k = (order[r] + 1) % 3;
        const index_t u = A[t][k];
        if (u == invalid_index) {
          if (kb < 0) kb = k;
          continue;
        }
        if (u == prev && r + 1 < 3 && bary[order[r + 1]] < -opt_.on_edge_tolerance) continue;  // avoid ping-pong
        next = u;
        break;
      }
      if (next == invalid_index) {
        if (kb < 0) return Located::failed;
        t_out = t;
        k_out = kb;
        return Located::outside;
      }
      prev = t;
      t = next;
    }
    return Located::failed;
  }

  // Fallback when the greedy walk cycles (it can on a coarse curved mesh): breadth-first search over
  // the triangles near t0; the triangle containing p's projection with p nearest to its plane wins,
  // else the boundary edge of the visited triangles that p lies beyond, nearest first.
  // `clamp`: whether the last resort below may be taken (false: failed instead).
  Located locate_by_search(const Vec3& p, index_t t0, index_t& t_out, std::array<double, 3>& bary, int& k_out, bool clamp) {
    std::vector<index_t>& search_list = scratch->list;
    scratch->start();
    search_list.clear();
    if (!own(t0)) return Located::foreign;
    search_list.push_back(t0);
    scratch->insert(t0);
    double best_in = std::numeric_limits<double>::infinity(), best_out = best_in;
    index_t tin = invalid_index, tout = invalid_index;
    int kout = -1;
    std::array<double, 3> bin{};
    for (std::size_t q = 0; q < search_list.size() && q < kSearchTriangles; ++q) {
      const index_t t = search_list[q];
      const Vec3 &a = P[T[t][0]], &b = P[T[t][1]], &c = P[T[t][2]];
      const Vec3 nrm = (b - a).cross(c - a);
      const double n2 = nrm.squaredNorm();
      if (n2 > 0) {
        std::array<double, 3> l{};
        l[0] = (c - b).cross(p - b).dot(nrm) / n2;
        l[1] = (a - c).cross(p - c).dot(nrm) / n2;
        l[2] = 1.0 - l[0] - l[1];
        const double h = std::fabs((p - a).dot(nrm)) / std::sqrt(n2);
        // Only triangles next to p count: on a closed surface a far sheet (the other side of a
        // sphere) also "contains" the projection.
        const double lmax = std::sqrt(std::max({(b - a).squaredNorm(), (c - b).squaredNorm(), (a - c).squaredNorm()}));
        const bool near = h <= 0.5 * lmax && (p - (a + b + c) / 3.0).norm() <= 1.5 * lmax;
        if (!near) {
        } else if (std::min({l[0], l[1], l[2]}) >= -opt_.on_edge_tolerance) {
          if (h < best_in) best_in = h, tin = t, bin = l;
        } else {
          for (int i = 0; i < 3; ++i) {
            const int e = (i + 1) % 3;
            if (A[t][e] != invalid_index || !(l[i] < 0)) continue;
            const double dist = (p - 0.5 * (P[T[t][e]] + P[T[t][(e + 1) % 3]])).norm();
            if (dist < best_out) best_out = dist, tout = t, kout = e;
          }
        }
      }
      for (int e = 0; e < 3; ++e) {
        const index_t u = A[t][e];
        if (u == invalid_index || !scratch->insert(u)) continue;
        if (!own(u)) return Located::foreign;  // (the choice below may take any listed triangle)
        search_list.push_back(u);
      }
    }
    if (tin != invalid_index) {
      t_out = tin;
      bary = bin;
      return Located::inside;
    }
    if (tout != invalid_index) {
      t_out = tout;
      k_out = kout;
      return Located::outside;
    }
    // No triangle holds the projection and no boundary is near: p lies in the normal cone of a
    // convex vertex of the (coarse) mesh, where the projections onto all adjacent planes miss their
    // triangles. Take the visited triangle with the largest minimum coordinate and clamp.
    if (!clamp) return Located::failed;
    double best_min = -0.5;
    for (const index_t t : search_list) {
      std::array<double, 3> l{};
      if (!barycentric(p, t, l)) continue;
      const Vec3 &a = P[T[t][0]], &b = P[T[t][1]], &c = P[T[t][2]];
      const double lmax = std::sqrt(std::max({(b - a).squaredNorm(), (c - b).squaredNorm(), (a - c).squaredNorm()}));
      if ((p - (a + b + c) / 3.0).norm() > 1.5 * lmax) continue;
      const double mn = std::min({l[0], l[1], l[2]});
      if (mn > best_min) best_min = mn, tin = t, bin = l;
    }
    if (tin == invalid_index) return Located::failed;
    double sum = 0;
    for (double& x : bin) sum += (x = std::max(x, 0.0));
    for (double& x : bin) x /= sum;
    t_out = tin;
    bary = bin;
    ++clamped;
    return Located::inside;
  }

  bool barycentric(const Vec3& p, index_t t, std::array<double, 3>& l) const {
    const Vec3 &a = P[T[t][0]], &b = P[T[t][1]], &c = P[T[t][2]];
    const Vec3 nrm = (b - a).cross(c - a);
    const double n2 = nrm.squaredNorm();
    if (!(n2 > 0)) return false;
    l[0] = (c - b).cross(p - b).dot(nrm) / n2;
    l[1] = (a - c).cross(p - c).dot(nrm) / n2;
    l[2] = 1.0 - l[0] - l[1];
    return true;
  }

  // Projection of p falls on vertex v of t: among v's triangles, the one where p's smallest
  // coordinate is largest (p is above v, off the surface, so some neighbouring plane sees it inside).
  index_t best_in_star(const Vec3& p, index_t v, std::array<double, 3>& bary) const {
    index_t best = invalid_index;
    double best_min = -std::numeric_limits<double>::infinity();
    const index_t t0 = vt[v];
    for (int dir = 0; dir < 2; ++dir) {
      index_t t = t0;
      const int ka = slot_of_vertex(T[t], v);
      index_t q = T[t][(ka + 1 + dir) % 3];
      for (std::size_t guard = 0; guard < 4096; ++guard) {
        std::array<double, 3> l{};
        if (barycentric(p, t, l) && std::min({l[0], l[1], l[2]}) > best_min) best_min = std::min({l[0], l[1], l[2]}), best = t, bary = l;
        const int e = slot_of_edge(t, v, q);
        const index_t u = A[t][e];
        if (u == invalid_index || u == t0) break;
        const int ku = slot_of_vertex(T[u], v);
        const index_t r1 = T[u][(ku + 1) % 3], r2 = T[u][(ku + 2) % 3];
        q = r1 == q ? r2 : r1;
        t = u;
      }
    }
    return best;
  }

  // Visited set of the fallback search: it lists at most kSearchTriangles triangles and their
  // neighbours, so a fixed open-addressing table does (an array over all triangles cost 12 bytes
  // per point per thread); an epoch counter empties it in O(1). One per thread.
  struct SearchScratch {
    static constexpr std::size_t kSlots = 1024;  // > 4 * kSearchTriangles: never full
    std::vector<index_t> list;
    std::array<index_t, kSlots> key{};
    std::array<std::uint32_t, kSlots> epoch_of{};
    std::uint32_t epoch = 0;
    void start() {
      if (++epoch == 0) epoch_of.fill(0), epoch = 1;
    }
    bool insert(index_t t) {  // false if already there
      for (std::size_t h = (std::size_t{t} * 0x9E3779B1u) & (kSlots - 1);; h = (h + 1) & (kSlots - 1)) {
        if (epoch_of[h] != epoch) {
          epoch_of[h] = epoch;
          key[h] = t;
          return true;
        }
        if (key[h] == t) return false;
      }
    }
  };
  SearchScratch own_scratch;
  SearchScratch* scratch = &own_scratch;
  std::size_t walk_failures = 0, attach_refusals = 0, clamped = 0, vertex_hits = 0;
  bool touched_foreign = false;  // a boundary fan reached another block's vertex
  std::vector<std::pair<index_t, int>> border_edges;  // flips refused because the other side is not own

  // deferred: the insertion needs triangles of another block (nothing was changed).
  enum class Insert { ok, duplicate, failed, deferred };
  // `start`: the walk's start triangle; `start2` (or invalid_index): a second one, tried (walk,
  // then search) when the walk and the search from `start` find no triangle; the search's clamp
  // to the nearest triangle comes after both (taken first, the clamp put one of the two unused
  // bunny points onto a vertex none of whose triangles holds its projection - a vertex hit, left
  // out in every retry - while the walk from the second start finds the triangle that holds it).
  Insert insert(index_t p, index_t start, index_t start2, std::vector<index_t>& stack, const CsrGraph& graph) {
    index_t t = invalid_index;
    std::array<double, 3> bary{};
    int k = -1;
    if (guarded() && region.end_slot - region.next_slot < 4) return Insert::deferred;  // the block's slots ran out
    Located where = locate(P[p], start, t, bary, k);
    stack.clear();
    const bool second = start2 != invalid_index;
    if (where == Located::failed) where = locate_by_search(P[p], start, t, bary, k, !second);
    if (where == Located::failed && second) {
      where = locate(P[p], start2, t, bary, k);
      if (where == Located::failed) where = locate_by_search(P[p], start2, t, bary, k, false);
      if (where == Located::failed) where = locate_by_search(P[p], start, t, bary, k, true);
    }
    if (where == Located::foreign) return Insert::deferred;
    if (where == Located::failed) {
      ++walk_failures;
      return Insert::failed;
    }
    if (where == Located::outside && boundary_edge_to_split(t, p, k) == k) {
      split_edge(t, k, p, stack);
    } else if (where == Located::outside) {
      const Attach a = attach(t, k, p, stack, graph);
      if (a == Attach::foreign) return Insert::deferred;
      if (a == Attach::refused) {
        ++attach_refusals;
        return Insert::failed;
      }
    } else {
      for (int i = 0; i < 3; ++i)
        if (P[T[t][i]] == P[p]) return Insert::duplicate;
      int small = 0, which = -1;
      for (int i = 0; i < 3; ++i)
        if (bary[i] <= opt_.on_edge_tolerance) {
          ++small;
          which = i;
        }
      if (small >= 2) {
        // Projection on a vertex: a true duplicate, or p above that vertex (retry in its star).
        int big = 0;
        for (int i = 1; i < 3; ++i)
          if (bary[i] > bary[big]) big = i;
        const index_t v = T[t][big];
        const double scale = (P[T[t][0]] - P[T[t][1]]).norm() + (P[T[t][1]] - P[T[t][2]]).norm();
        if ((P[v] - P[p]).norm() <= 1e-12 * scale) return Insert::duplicate;
        const index_t t2 = best_in_star(P[p], v, bary);
        if (t2 == invalid_index) return Insert::failed;
        if (!own(t2)) return Insert::deferred;
        t = t2;
        small = 0;
        for (int i = 0; i < 3; ++i)
          if (bary[i] <= opt_.on_edge_tolerance) {
            ++small;
            which = i;
          }
        if (small >= 2) {
          ++vertex_hits;
          return Insert::failed;
        }
      }
      if (small == 0) {
        const int e = boundary_edge_to_split(t, p, -1);
        if (e >= 0) small = 1, which = (e + 2) % 3;  // edge slot e is opposite vertex e + 2
      }
      if (small == 1) {
        const index_t u = A[t][(which + 1) % 3];
        if (u != invalid_index && !own(u)) return Insert::deferred;
        split_edge(t, (which + 1) % 3, p, stack);
      } else {
        split_triangle(t, p, stack);
      }
    }
    legalize(p, stack);
    return Insert::ok;
  }

 private:
  const ReinsertOptions& opt_;
};

// Sums the counters of a block's worker into the total (flip_cap_reached: any).
void add_counts(ReinsertDiagnostics& into, const ReinsertDiagnostics& b) {
  into.inserted += b.inserted;
  into.triangle_splits += b.triangle_splits;
  into.edge_splits += b.edge_splits;
  into.boundary_attachments += b.boundary_attachments;
  into.duplicates += b.duplicates;
  into.flips += b.flips;
  into.flips_refused_existing += b.flips_refused_existing;
  into.flips_refused_fold += b.flips_refused_fold;
  into.seam_moves += b.seam_moves;
  into.attach_fallbacks += b.attach_fallbacks;
  into.ears_closed += b.ears_closed;
  into.flip_cap_reached = into.flip_cap_reached || b.flip_cap_reached;
}

}  // namespace

std::size_t delaunay_flip_pass(const PointView& points, std::vector<Triangle>& triangles, const ReinsertOptions& options) {
  for (const Triangle& t : triangles)
    for (const index_t v : t)
      if (v >= points.size()) throw Error(ErrorCode::invalid_argument, "delaunay_flip_pass: triangle index >= point count");
  MeshArrays store(points);
  FlipMesh mesh(store, options);
  mesh.build(triangles);
  mesh.flip_cap = 64 * triangles.size() + 1024;
  mesh.global_pass();
  triangles = mesh.T;
  return mesh.d.flips;
}

namespace {

// Morton code of p in the box [lo, lo + ext] (21 bits per axis); `shifted`: in a box moved by a
// third of its size on every axis, so that no cell face of the shifted grid lies on one of the
// other at any level (a third is never a dyadic fraction).
std::uint64_t morton_in_box(const Vec3& p, const Vec3& lo, const Vec3& ext, bool shifted) {
  std::uint64_t code = 0;
  for (int c = 0; c < 3; ++c) {
    double f = std::clamp((p[c] - lo[c]) / ext[c], 0.0, 1.0);
    if (!std::isfinite(f)) f = 0;
    if (shifted) f = (3 * f + 1) / 4;
    code |= detail::spread21(static_cast<std::uint64_t>(f * 2097151.0)) << c;
  }
  return code;
}

// The owned points of insertion_order() in index order, the unowned ones aside; validates owner and hop.
void collect_owned(std::span<const index_t> owner, std::span<const std::uint32_t> hop, detail::InsertionOrder& o) {
  const std::size_t n = owner.size();
  o.order.clear();
  o.unowned.clear();
  o.order.reserve(n);
  for (std::size_t v = 0; v < n; ++v) {
    if (owner[v] == invalid_index) {
      o.unowned.push_back(static_cast<index_t>(v));
      continue;
    }
    if (owner[v] >= n || hop[v] == std::numeric_limits<std::uint32_t>::max())
      throw Error(ErrorCode::invalid_argument, "reinsert_points: point " + std::to_string(v) +
                                                   " has an owner >= n or no hop distance");
    o.order.push_back(static_cast<index_t>(v));
  }
}

// (site Morton code, hop, point key) order of o.order (o.key set): a parallel sort by point key,
// then two stable counting sorts (hop, then the rank of the owner's code). O(n log n) for the
// first, O(n) for the others. Every region (site owning a point, placed or not) gets a rank, so
// that the blocks of the parallel phase cover the mesh's vertices too.
void sort_insertion_order(const PointView& points, std::span<const index_t> owner, std::span<const std::uint32_t> hop,
                          detail::InsertionOrder& o) {
  const std::size_t n = owner.size();
  const std::vector<std::uint64_t>& key = o.key;
  std::vector<index_t>& order = o.order;
  auto key_less = [&](index_t a, index_t b) { return key[a] != key[b] ? key[a] < key[b] : a < b; };
  {
    // (key, index) pairs sort in key_less order without the indirection's cache misses.
    std::vector<std::pair<std::uint64_t, index_t>> by_key(order.size());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, order.size(), 16384), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) by_key[i] = {key[order[i]], order[i]};
    });
    tbb::parallel_sort(by_key.begin(), by_key.end());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, order.size(), 16384), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) order[i] = by_key[i].second;
    });
  }
  std::vector<std::uint8_t> is_region(n, 0), owns_points(n, 0);
  for (const index_t v : order) {
    is_region[owner[v]] = 1;
    if (owner[v] != v) owns_points[owner[v]] = 1;
  }
  std::vector<index_t>& regions = o.regions;
  regions.clear();
  for (std::size_t v = 0; v < n; ++v)
    if (is_region[v]) regions.push_back(static_cast<index_t>(v));
  // Regions in Morton order of their sites (in the bounding box of the sites that own points
  // other than themselves): as independent of the input order as the keys, and it keeps
  // consecutive regions near each other in memory (hash order made the insertions twice as slow
  // at 1e6 points).
  Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (const index_t v : regions)
    if (owns_points[v]) lo = lo.cwiseMin(points.point(v)), hi = hi.cwiseMax(points.point(v));
  o.lo = lo;
  o.ext = (hi - lo).cwiseMax(Vec3::Constant(std::numeric_limits<double>::min()));
  std::vector<std::pair<std::uint64_t, index_t>> by_code;
  by_code.reserve(regions.size());
  for (const index_t v : regions) by_code.emplace_back(morton_in_box(points.point(v), o.lo, o.ext, false), v);
  std::sort(by_code.begin(), by_code.end(), [&](const auto& a, const auto& b) {
    return a.first != b.first ? a.first < b.first : key_less(a.second, b.second);
  });
  std::vector<index_t>& rank = o.rank;
  rank.assign(n, 0);
  for (std::size_t i = 0; i < regions.size(); ++i) regions[i] = by_code[i].second;
  for (std::size_t i = 0; i < regions.size(); ++i) rank[regions[i]] = static_cast<index_t>(i);
  std::uint32_t max_hop = 0;
  for (const index_t v : order) max_hop = std::max(max_hop, hop[v]);
  std::vector<std::size_t> count(static_cast<std::size_t>(max_hop) + 2, 0);
  for (const index_t v : order) ++count[hop[v] + 1];
  for (std::size_t i = 1; i < count.size(); ++i) count[i] += count[i - 1];
  std::vector<index_t> tmp(order.size());
  for (const index_t v : order) tmp[count[hop[v]]++] = v;
  std::vector<std::size_t> per_region(regions.size(), 0);
  for (const index_t v : tmp) ++per_region[rank[owner[v]]];
  count.assign(regions.size() + 1, 0);
  for (std::size_t r = 0; r < regions.size(); ++r) count[r + 1] = count[r] + per_region[r];
  for (const index_t v : tmp) order[count[rank[owner[v]]]++] = v;
}

}  // namespace

namespace detail {

InsertionOrder insertion_order(const PointView& points, std::span<const index_t> owner, std::span<const std::uint32_t> hop,
                               std::span<const std::uint64_t> key) {
  if (owner.size() != points.size() || hop.size() != points.size())
    throw Error(ErrorCode::invalid_argument, "reinsert_points: owner and hop must have one entry per point (" +
                                                 std::to_string(points.size()) + ")");
  InsertionOrder o;
  if (!key.empty() && key.size() != points.size())
    throw Error(ErrorCode::invalid_argument, "reinsert_points: the key must have one entry per point (" +
                                                 std::to_string(points.size()) + ")");
  collect_owned(owner, hop, o);
  o.key = key.empty() ? coordinate_priorities(points, 0) : std::vector<std::uint64_t>(key.begin(), key.end());
  sort_insertion_order(points, owner, hop, o);
  return o;
}

}  // namespace detail

namespace {

ReconstructedMesh reinsert_with_order(const PointView& points, const CsrGraph& graph, std::span<const index_t> owner,
                                      std::span<const std::uint32_t> hop, const SiteMesh& site_mesh,
                                      const ReinsertOptions& options, std::span<const float> normals,
                                      std::span<const std::uint8_t> boundary, detail::InsertionOrder* given,
                                      bool with_vertices) {
  const std::size_t n = points.size();
  if (graph.vertex_count() != n || owner.size() != n || hop.size() != n)
    throw Error(ErrorCode::invalid_argument, "reinsert_points: graph, owner and hop must have one entry per point (" +
                                                 std::to_string(n) + ")");
  for (std::size_t t = 0; t < site_mesh.triangles.size(); ++t)
    for (const index_t v : site_mesh.triangles[t])
      if (v >= n)
        throw Error(ErrorCode::invalid_argument, "reinsert_points: site triangle " + std::to_string(t) + " has an index >= n");

  MeshArrays store(points);
  FlipMesh mesh(store, options);
  // Every order below derives from the points' coordinates, not their positions in the input,
  // so a shuffled input gives the same mesh up to relabelling: site triangles are written in key
  // order and sorted by key, regions are taken by their site's key, points within a hop by their
  // own key (exact duplicates share a key and fall back to the index). The site mesh's own
  // winding is dropped here (orient_by_bfs orients each component from its first triangle): the
  // faces stage may orient a component either way depending on the input order, and a mirrored
  // start made the insertions round differently - on a noisy random hemisphere 5% of the
  // triangles differed between two orders of the same points.
  //
  // Order: region, hop, index, over every point a site owns (insertion_order.hpp). It reads the
  // regions and the coordinates only, not the site mesh, so it is built beside the site mesh's
  // preparation (build, orientation, Delaunay pass, boundary refinement: mostly sequential code) -
  // here, or by the caller beside the faces stage - and the points that preparation put in the mesh
  // (sites with triangles, points placed by the boundary refinement) are dropped from it
  // afterwards.
  detail::InsertionOrder own;
  detail::InsertionOrder& o = given != nullptr ? *given : own;
  if (given == nullptr) {
    collect_owned(owner, hop, o);
    o.key = coordinate_priorities(points, 0);
  } else if (o.key.size() != n || o.rank.size() != n) {
    throw Error(ErrorCode::invalid_argument, "reinsert_points: the insertion order is not one of these points");
  }
  const std::vector<std::uint64_t>& key = o.key;
  auto key_less = [&](index_t a, index_t b) { return key[a] != key[b] ? key[a] < key[b] : a < b; };
  auto prepare_site_mesh = [&] {
    std::vector<Triangle> site_tris(site_mesh.triangles);
    for (Triangle& t : site_tris) std::sort(t.begin(), t.end(), key_less);
    std::sort(site_tris.begin(), site_tris.end(), [&](const Triangle& a, const Triangle& b) {
      for (int i = 0; i < 3; ++i)
        if (a[i] != b[i]) return key_less(a[i], b[i]);
      return false;
    });
    mesh.build(site_tris);
    mesh.orient_by_bfs();
    mesh.flip_cap = 64 * n + 4096;
    if (options.delaunay_passes) mesh.global_pass();
    if (normals.size() == 3 * n) store.N = normals;
    if (boundary.size() == n) store.F = boundary;
    if (options.refine_boundary) {
      mesh.d.boundary_splits = mesh.refine_boundary(owner, boundary.size() == n ? boundary : std::span<const std::uint8_t>{}, graph);
      mesh.d.inserted += mesh.d.boundary_splits;
    }
  };
  if (given == nullptr)
    tbb::parallel_invoke(prepare_site_mesh, [&] { sort_insertion_order(points, owner, hop, o); });
  else
    prepare_site_mesh();
  std::vector<index_t>& order = o.order;
  const std::vector<index_t>& regions = o.regions;
  const std::vector<index_t>& rank = o.rank;
  auto morton = [&](index_t v, bool shifted) { return morton_in_box(mesh.P[v], o.lo, o.ext, shifted); };
  for (const index_t v : o.unowned) mesh.d.unowned += mesh.vt[v] == invalid_index;
  order.erase(std::remove_if(order.begin(), order.end(), [&](index_t v) { return mesh.vt[v] != invalid_index; }), order.end());
  std::vector<std::size_t> region_count(regions.size(), 0);  // points of `order` per rank
  for (const index_t v : order) ++region_count[rank[owner[v]]];

  std::vector<index_t> stack;
  std::vector<index_t> failed;
  // Walk starts for p: first the closest inserted graph neighbour one hop nearer the site, else
  // any inserted neighbour, else the site; second the closest inserted neighbour of any kind (or
  // invalid_index when that is the first), tried only when the first start finds no triangle. A
  // confined worker looks at its own block's points only.
  // (The second start fixed the last unused points of the bunny scan, 2 of 37 706 before, 0
  // after: on its coarse bottom and at an ear tip the first start lay 9 and 2.4 mean spacings
  // away across a curved part, the walk from there failed and the search around it found no
  // triangle holding p (or only the clamp), while neighbours 0.65 and 0.4 spacings away had been
  // inserted long before.)
  auto start_of = [&](const FlipMesh& m, index_t p) -> std::pair<index_t, index_t> {
    index_t best = invalid_index, any = invalid_index, nearest = invalid_index;
    double best_d = std::numeric_limits<double>::infinity(), any_d = best_d, nearest_d = best_d;
    for (const index_t q : graph.neighbours_of(p)) {
      if (!m.own_vertex(q) || m.vt[q] == invalid_index) continue;
      const double dd = (m.P[q] - m.P[p]).squaredNorm();
      if (dd < nearest_d || (dd == nearest_d && key_less(q, nearest))) nearest_d = dd, nearest = q;
      if (owner[q] == owner[p] && hop[q] + 1 == hop[p]) {
        if (dd < best_d || (dd == best_d && key_less(q, best))) best_d = dd, best = q;
      } else if (dd < any_d || (dd == any_d && key_less(q, any))) {
        any_d = dd, any = q;
      }
    }
    const index_t first = best != invalid_index ? best : any;
    if (first == invalid_index) return {m.vt[owner[p]], invalid_index};
    return {m.vt[first], nearest == first ? invalid_index : m.vt[nearest]};
  };
  auto run = [&](FlipMesh& m, std::span<const index_t> list, std::vector<index_t>& fail, std::vector<index_t>& stk) {
    index_t deferred_region = invalid_index;
    for (const index_t p : list) {
      // A confined worker that defers a point defers the rest of its region too: a region's
      // points go in centre out, and inserting its outer points around a gap left by a deferred
      // inner one leaves slivers that fold (measured: folded faces 0 -> 23-54 on a 20k torus).
      if (m.guarded() && owner[p] == deferred_region) {
        fail.push_back(p);
        continue;
      }
      const auto [t0, t1] = start_of(m, p);
      if (t0 == invalid_index) {
        fail.push_back(p);
        deferred_region = owner[p];
        continue;
      }
      switch (m.insert(p, t0, t1, stk, graph)) {
        case FlipMesh::Insert::ok: ++m.d.inserted; break;
        case FlipMesh::Insert::duplicate: ++m.d.duplicates; break;
        case FlipMesh::Insert::failed:
        case FlipMesh::Insert::deferred:
          fail.push_back(p);
          deferred_region = owner[p];
          break;
      }
    }
  };

  // Region-parallel phase. The regions, in rank order, are cut into blocks of about
  // `region_points` points to insert (a number fixed by the input, not by the thread count); each
  // block inserts its points into its own part of the mesh, confined as RegionGuard describes,
  // and defers what would reach beyond it. The deferred points lie along the blocks' borders: a
  // second round cuts the regions into blocks along the Morton order of a shifted grid, whose
  // borders cross the first ones instead of following them, and what it defers in turn follows
  // sequentially, in order. (Measured on a 1e6-point torus, 2 threads: 7 / 14 / 29 blocks defer
  // 13 / 20 / 28% of the points in the first round and leave 0.7 / 3.4 / 6.8% after the second;
  // the same cut shifted by half a block in the first order left 7% of 13%: Morton blocks share
  // the faces of the coarse cells.)
  // Between one and two block sizes the points are cut in two halves: a 1e5-point sphere reinserts
  // 1.45x faster at 2 threads (0.146 -> 0.101 s, median of 7), and on 17 1e5-point samples of
  // libcgal-demo meshes and 31 scans the topology and the hop count stay the same (see the README).
  // Four or five blocks were no faster there (reinsert 0.100-0.106 s: more points deferred to the
  // later rounds), and blocks of 8192 from 16 384 points on left the 40k flat ellipsoid's 3-hop
  // round without the very long side that makes it refine (FlatEllipsoid test); with this rule
  // 40k points stay sequential.
  std::size_t blocks =
      options.region_points == 0 ? 1 : std::clamp<std::size_t>(order.size() / options.region_points, 1, 4096);
  if (blocks == 1 && options.region_points != 0 && order.size() >= options.region_points) blocks = 2;
  // Block of each region (by rank), for the first round: consecutive ranks of about equal point
  // counts; for the second: the same cut along the shifted Morton order.
  auto cut_blocks = [&](bool shifted) {
    std::vector<std::uint16_t> region_block(regions.size());
    std::vector<index_t> by = regions;
    if (shifted) {
      std::vector<std::pair<std::uint64_t, index_t>> by_code;
      by_code.reserve(regions.size());
      for (const index_t v : regions) by_code.emplace_back(morton(v, true), v);
      std::sort(by_code.begin(), by_code.end(), [&](const auto& a, const auto& b) {
        return a.first != b.first ? a.first < b.first : rank[a.second] < rank[b.second];
      });
      for (std::size_t i = 0; i < by.size(); ++i) by[i] = by_code[i].second;
    }
    std::size_t before = 0;
    for (const index_t site : by) {
      region_block[rank[site]] = static_cast<std::uint16_t>(std::min(blocks - 1, before * blocks / order.size()));
      before += region_count[rank[site]];
    }
    return region_block;
  };
  // One parallel round over `list` (in order); returns the points it deferred, in order.
  auto parallel_round = [&](std::span<const index_t> list, const std::vector<std::uint16_t>& region_block) {
    constexpr std::uint16_t kShared = std::numeric_limits<std::uint16_t>::max();
    // Each block's points, in list order (a stable counting sort by block).
    std::vector<std::size_t> block_begin(blocks + 1, 0);
    for (const index_t p : list) ++block_begin[region_block[rank[owner[p]]] + 1];
    for (std::size_t b = 0; b < blocks; ++b) block_begin[b + 1] += block_begin[b];
    std::vector<index_t> by_block(list.size());
    {
      std::vector<std::size_t> fill(block_begin.begin(), block_begin.end() - 1);
      for (const index_t p : list) by_block[fill[region_block[rank[owner[p]]]]++] = p;
    }
    // The block maps and the start triangles below are element-wise, so parallel (sequential,
    // these passes over n and over the triangles were a tenth of the stage's sequential work).
    constexpr std::size_t kGrain = 16384;
    std::vector<std::uint16_t> vert_block(n, kShared);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, kGrain), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t v = r.begin(); v < r.end(); ++v)
        if (owner[v] < n) vert_block[v] = region_block[rank[owner[v]]];
    });
    const std::size_t first_slot = store.T.size();
    std::vector<std::uint16_t> tri_block(first_slot, kShared);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, first_slot, kGrain), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t t = r.begin(); t < r.end(); ++t) {
        const Triangle& tr = store.T[t];
        if (vert_block[tr[0]] == vert_block[tr[1]] && vert_block[tr[0]] == vert_block[tr[2]]) tri_block[t] = vert_block[tr[0]];
      }
    });
    // Each vertex whose start triangle is shared starts from its own block's first triangle (in
    // index order) where it has one: an atomic minimum over the vertex's own triangles, so the
    // same vt for any schedule.
    {
      std::vector<std::uint8_t> moves(n, 0);  // vt[v] is a shared triangle
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, kGrain), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t v = r.begin(); v < r.end(); ++v)
          moves[v] = store.vt[v] != invalid_index && tri_block[store.vt[v]] == kShared;
      });
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, first_slot, kGrain), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t t = r.begin(); t < r.end(); ++t) {
          if (tri_block[t] == kShared) continue;
          const index_t ti = static_cast<index_t>(t);
          for (const index_t v : store.T[t]) {
            if (!moves[v]) continue;
            std::atomic_ref<index_t> at(store.vt[v]);
            index_t cur = at.load(std::memory_order_relaxed);
            while ((tri_block[cur] == kShared || ti < cur) && !at.compare_exchange_weak(cur, ti, std::memory_order_relaxed)) {
            }
          }
        }
      });
    }
    // Slots: at most 2 new triangles per point except where an attachment closes ears (3); a
    // block that runs short defers the rest of its points.
    std::vector<std::size_t> slot_begin(blocks + 1);
    slot_begin[0] = first_slot;
    for (std::size_t b = 0; b < blocks; ++b) {
      const std::size_t m = block_begin[b + 1] - block_begin[b];
      slot_begin[b + 1] = slot_begin[b] + 2 * m + m / 8 + 16;
    }
    if (slot_begin[blocks] >= std::size_t{invalid_index})
      throw Error(ErrorCode::invalid_argument, "reinsert_points: too many triangles for 32-bit indices");
    store.T.resize(slot_begin[blocks], Triangle{invalid_index, invalid_index, invalid_index});
    store.A.resize(slot_begin[blocks], {invalid_index, invalid_index, invalid_index});
    tri_block.resize(slot_begin[blocks]);
    for (std::size_t b = 0; b < blocks; ++b)
      std::fill(tri_block.begin() + static_cast<std::ptrdiff_t>(slot_begin[b]),
                tri_block.begin() + static_cast<std::ptrdiff_t>(slot_begin[b + 1]), static_cast<std::uint16_t>(b));

    std::vector<std::vector<index_t>> deferred(blocks);
    std::vector<ReinsertDiagnostics> block_diag(blocks);
    std::vector<std::array<std::size_t, 4>> block_counts(blocks);
    std::vector<std::vector<std::pair<index_t, int>>> block_border(blocks);
    std::vector<index_t> used_end(blocks);
    tbb::enumerable_thread_specific<FlipMesh::SearchScratch> scratch;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks, 1), [&](const tbb::blocked_range<std::size_t>& range) {
      std::vector<index_t> stk;
      for (std::size_t b = range.begin(); b != range.end(); ++b) {
        FlipMesh w(store, options);
        w.scratch = &scratch.local();
        w.region = {tri_block, vert_block, static_cast<std::uint16_t>(b), static_cast<index_t>(slot_begin[b]),
                    static_cast<index_t>(slot_begin[b + 1])};
        w.flip_cap = 64 * (block_begin[b + 1] - block_begin[b]) + 4096;
        run(w, std::span<const index_t>(by_block).subspan(block_begin[b], block_begin[b + 1] - block_begin[b]),
            deferred[b], stk);
        block_diag[b] = w.d;
        block_counts[b] = {w.walk_failures, w.attach_refusals, w.clamped, w.vertex_hits};
        used_end[b] = w.region.next_slot;
        block_border[b].swap(w.border_edges);
      }
    });
    std::vector<std::uint8_t> is_left(n, 0);
    for (std::size_t b = 0; b < blocks; ++b) {
      add_counts(mesh.d, block_diag[b]);
      mesh.walk_failures += block_counts[b][0];
      mesh.attach_refusals += block_counts[b][1];
      mesh.clamped += block_counts[b][2];
      mesh.vertex_hits += block_counts[b][3];
      for (const index_t p : deferred[b]) is_left[p] = 1;
    }
    std::vector<index_t> left;
    for (const index_t p : list)
      if (is_left[p]) left.push_back(p);
    // Close the unused slots of each block's range.
    std::vector<index_t> new_id(store.T.size(), invalid_index);
    index_t w = 0;
    for (std::size_t t = 0; t < first_slot; ++t) new_id[t] = w++;
    for (std::size_t b = 0; b < blocks; ++b)
      for (std::size_t t = slot_begin[b]; t < used_end[b]; ++t) new_id[t] = w++;
    mesh.compact(new_id, w);
    // The edges between blocks that wanted a flip: Lawson flips there before the next points
    // are located across them (without: folds at the borders, 0 -> 3 on a 20k torus in 9 blocks).
    if (options.delaunay_passes) {
      std::vector<std::pair<index_t, int>> queue;
      for (std::size_t b = blocks; b-- > 0;)
        for (auto it = block_border[b].rbegin(); it != block_border[b].rend(); ++it) queue.emplace_back(new_id[it->first], it->second);
      mesh.flip_queue(queue);
    }
    return left;
  };
  std::vector<index_t> pending;  // points left for the sequential phase, in order
  if (blocks > 1) {
    pending = parallel_round(order, cut_blocks(false));
    mesh.d.deferred = pending.size();
    pending = parallel_round(pending, cut_blocks(true));
    mesh.d.deferred_twice = pending.size();
  } else {
    pending.swap(order);
  }
  mesh.d.regions = blocks;
  run(mesh, pending, failed, stack);
  for (int retry = 0; retry < 3 && !failed.empty(); ++retry) {
    mesh.allow_fallback = retry == 2;
    std::vector<index_t> again;
    run(mesh, failed, again, stack);
    failed.swap(again);
  }
  mesh.d.locate_failures = failed.size();
  mesh.d.walk_failures = mesh.walk_failures;
  mesh.d.attach_refusals = mesh.attach_refusals;
  mesh.d.clamped_locations = mesh.clamped;
  mesh.d.vertex_hits = mesh.vertex_hits;
  {
    const bool with_normals = normals.size() == 3 * n;
    FlipMesh::EndQueues q = mesh.end_queues(graph, options.delaunay_passes, with_normals);
    mesh.track_changes();
    if (options.delaunay_passes) mesh.global_pass(std::move(q.delaunay));
    if (with_normals) {
      mesh.d.long_edge_flips = mesh.repair_long_edges(graph, normals, mesh.refreshed_queue(q.long_edges, FlipMesh::kLongEdge, graph));
      mesh.d.fold_flips = mesh.unfold_edges(normals, mesh.refreshed_queue(q.folds, FlipMesh::kFolded, graph));
    }
  }
  mesh.d.peeled = options.peel_boundary ? mesh.peel(std::cos(options.peel_angle_degrees * std::numbers::pi / 180.0)) : 0;
  if (mesh.d.peeled > 0) {
    // Peeled triangles were unlinked already.
    std::vector<index_t> new_id(mesh.T.size(), invalid_index);
    index_t w = 0;
    for (std::size_t t = 0; t < mesh.T.size(); ++t)
      if (mesh.alive[t]) new_id[t] = w++;
    mesh.compact(new_id, w);
  }

  // The output passes read the final arrays only, so they run in parallel (serial they were
  // ~0.2 s of the stage at 1e6 points); the counts are integer sums, the same for any schedule.
  ReconstructedMesh out;
  out.diagnostics = mesh.d;
  const std::size_t nt = mesh.T.size();
  out.mesh.triangles.resize(3 * nt);
  if (with_vertices) {
    out.mesh.vertices.resize(3 * n);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i)
        for (int c = 0; c < 3; ++c) out.mesh.vertices[3 * i + c] = mesh.P[i][c];
    });
  }
  // Orientability: the site mesh was BFS-oriented and every operation keeps orientation, so seam
  // edges exist only in its non-orientable components.
  std::vector<std::uint8_t> used(n, 0);
  const bool count_seams = site_mesh.orientable;  // else the result is non-orientable whatever they are
  const auto [seams, boundary_edges] = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, nt, 8192), std::pair<std::size_t, std::size_t>{0, 0},
      [&](const tbb::blocked_range<std::size_t>& r, std::pair<std::size_t, std::size_t> acc) {
        for (std::size_t t = r.begin(); t < r.end(); ++t) {
          for (int k = 0; k < 3; ++k) {
            out.mesh.triangles[3 * t + k] = mesh.T[t][k];
            std::atomic_ref<std::uint8_t>(used[mesh.T[t][k]]).store(1, std::memory_order_relaxed);
            const index_t u = mesh.A[t][k];
            if (u == invalid_index) {
              ++acc.second;
              continue;
            }
            if (u < t || !count_seams) continue;
            // A seam: u runs along the edge in t's direction (a -> b) too.
            const int ka = FlipMesh::slot_of_vertex(mesh.T[u], mesh.T[t][k]);
            acc.first += ka >= 0 && mesh.T[u][next3(ka)] == mesh.T[t][next3(k)];
          }
        }
        return acc;
      },
      [](std::pair<std::size_t, std::size_t> a, std::pair<std::size_t, std::size_t> b) {
        return std::pair<std::size_t, std::size_t>{a.first + b.first, a.second + b.second};
      });
  out.orientable = site_mesh.orientable && seams == 0;
  for (std::size_t i = 0; i < n; ++i) out.used_points += used[i];
  used = std::vector<std::uint8_t>();
  if (boundary_edges == 0) return out;
  // Boundary loops from the adjacency: each boundary vertex of a manifold has two boundary edges.
  std::vector<std::array<index_t, 2>> bn(n, {invalid_index, invalid_index});
  std::size_t pinched = 0;
  // The boundary edges in (t, k) order by a parallel scan (the loop over every slot was sequential).
  for (const auto& [t, k] : mesh.edges_where([&](index_t e, int j) { return mesh.A[e][j] == invalid_index; })) {
    const index_t a = mesh.T[t][k], b = mesh.T[t][(k + 1) % 3];
    for (const auto& [v, w] : {std::pair{a, b}, std::pair{b, a}}) {
      if (bn[v][0] == invalid_index) bn[v][0] = w;
      else if (bn[v][1] == invalid_index) bn[v][1] = w;
      else ++pinched;
    }
  }
  (void)pinched;
  std::vector<std::uint8_t> on_loop(n, 0);
  for (std::size_t s = 0; s < n; ++s) {
    if (bn[s][0] == invalid_index || on_loop[s]) continue;
    std::vector<index_t> loop{static_cast<index_t>(s)};
    on_loop[s] = 1;
    index_t prev = static_cast<index_t>(s);
    index_t cur = std::min(bn[s][0], bn[s][1] == invalid_index ? bn[s][0] : bn[s][1]);
    while (cur != invalid_index && cur != s && !on_loop[cur]) {
      loop.push_back(cur);
      on_loop[cur] = 1;
      const index_t next = bn[cur][0] == prev ? bn[cur][1] : bn[cur][0];
      prev = cur;
      cur = next;
    }
    out.boundary_loops.push_back(std::move(loop));
  }
  return out;
}

}  // namespace

ReconstructedMesh reinsert_points(const PointView& points, const CsrGraph& graph, std::span<const index_t> owner,
                                  std::span<const std::uint32_t> hop, const SiteMesh& site_mesh,
                                  const ReinsertOptions& options, std::span<const float> normals,
                                  std::span<const std::uint8_t> boundary) {
  return reinsert_with_order(points, graph, owner, hop, site_mesh, options, normals, boundary, nullptr, true);
}

namespace detail {

ReconstructedMesh reinsert_points_in_order(const PointView& points, const CsrGraph& graph, std::span<const index_t> owner,
                                           std::span<const std::uint32_t> hop, const SiteMesh& site_mesh,
                                           const ReinsertOptions& options, std::span<const float> normals,
                                           std::span<const std::uint8_t> boundary, InsertionOrder&& order,
                                           bool with_vertices) {
  InsertionOrder o = std::move(order);
  return reinsert_with_order(points, graph, owner, hop, site_mesh, options, normals, boundary, &o, with_vertices);
}

}  // namespace detail

}  // namespace lfsrecon
