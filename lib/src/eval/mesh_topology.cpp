// Mesh topology: edge table by counting sort on the smaller endpoint, per-vertex fan check,
// union-find for components and (with parity) for orientability, and a boundary walk that turns
// around each vertex through the fan it arrived in. O(V + F) plus tiny per-bucket sorts.
// Parallel parts (degeneracy tests, bucket sorts, fan checks) write per-element results that are
// reduced in index order, so the output does not depend on the thread count.
#include "lfsrecon/eval/mesh_topology.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <string>

#include "lfsrecon/core/error.hpp"

namespace lfsrecon {
namespace detail {
namespace {

// A half-edge seen from the bucket of its smaller endpoint.
struct EdgeEntry {
  index_t hi;   // larger endpoint
  index_t hid;  // 3 * face + corner; the half-edge runs from corner to corner + 1
};

// Union-find with path halving; `parity` is used only by the orientation variant.
class UnionFind {
 public:
  explicit UnionFind(std::size_t n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), index_t{0}); }
  index_t find(index_t x) {
    while (parent_[x] != x) {
      parent_[x] = parent_[parent_[x]];
      x = parent_[x];
    }
    return x;
  }
  void unite(index_t a, index_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    // Smaller root wins: deterministic and keeps roots canonical.
    if (a < b) parent_[b] = a; else parent_[a] = b;
  }

 private:
  std::vector<index_t> parent_;
};

// Union-find where each element carries a flip bit relative to its parent: joining faces f, g
// with relation flip(f) xor flip(g) == r, and detecting a contradiction (a Moebius-like cycle).
class ParityUnionFind {
 public:
  explicit ParityUnionFind(std::size_t n) : parent_(n), parity_(n, 0), conflict_(n, 0) {
    std::iota(parent_.begin(), parent_.end(), index_t{0});
  }
  // Returns the root; `p` receives flip(x) xor flip(root).
  index_t find(index_t x, unsigned char& p) {
    unsigned char acc = 0;
    index_t r = x;
    while (parent_[r] != r) {
      acc ^= parity_[r];
      r = parent_[r];
    }
    // Second pass: point every node on the path straight at the root with its full parity.
    unsigned char rest = acc;
    while (parent_[x] != x) {
      const index_t next = parent_[x];
      const unsigned char own = parity_[x];
      parent_[x] = r;
      parity_[x] = rest;
      rest ^= own;
      x = next;
    }
    p = acc;
    return r;
  }
  void relate(index_t a, index_t b, unsigned char r) {
    unsigned char pa = 0, pb = 0;
    const index_t ra = find(a, pa);
    const index_t rb = find(b, pb);
    if (ra == rb) {
      if ((pa ^ pb) != r) conflict_[ra] = 1;
      return;
    }
    const index_t lo = std::min(ra, rb), hi = std::max(ra, rb);
    parent_[hi] = lo;
    parity_[hi] = static_cast<unsigned char>(pa ^ pb ^ r);
    conflict_[lo] = static_cast<unsigned char>(conflict_[lo] | conflict_[hi]);
  }
  bool conflict_of(index_t x) {
    unsigned char p = 0;
    return conflict_[find(x, p)] != 0;
  }

 private:
  std::vector<index_t> parent_;
  std::vector<unsigned char> parity_;
  std::vector<unsigned char> conflict_;
};

// Scale-relative zero-area test: |ab x ac| <= 1e-12 * (longest edge)^2. The cross product of two
// edges scales with the square of the edge length, so the ratio is a sine-like, unit-free quantity.
// The edges are divided by their largest coordinate first: squared lengths of 1e-160 or 1e160
// would underflow to 0 or overflow to inf and call every triangle degenerate.
bool zero_area(const TriangleMesh& m, index_t a, index_t b, index_t c) {
  const Eigen::Vector3d pa(m.vertices[3 * a], m.vertices[3 * a + 1], m.vertices[3 * a + 2]);
  const Eigen::Vector3d pb(m.vertices[3 * b], m.vertices[3 * b + 1], m.vertices[3 * b + 2]);
  const Eigen::Vector3d pc(m.vertices[3 * c], m.vertices[3 * c + 1], m.vertices[3 * c + 2]);
  Eigen::Vector3d ab = pb - pa, ac = pc - pa, bc = pc - pb;
  const double unit = std::max({ab.cwiseAbs().maxCoeff(), ac.cwiseAbs().maxCoeff(), bc.cwiseAbs().maxCoeff()});
  if (!(unit > 0) || !std::isfinite(unit)) return !(unit > 0);
  ab /= unit, ac /= unit, bc /= unit;
  const double scale = std::max({ab.squaredNorm(), ac.squaredNorm(), bc.squaredNorm()});
  return ab.cross(ac).norm() <= 1e-12 * scale;
}

struct LinkEntry {
  index_t vertex;  // link vertex
  index_t edge;    // index of the link edge within the fan
  bool operator<(const LinkEntry& o) const { return vertex != o.vertex ? vertex < o.vertex : edge < o.edge; }
};

// One disk or one half-disk: the link (edges a-b opposite v in each incident face) must be a
// single simple cycle or a single simple path. `faces` holds the incident faces.
bool fan_is_manifold(const std::vector<index_t>& tri, index_t v, const index_t* faces, std::size_t d,
                     std::vector<std::array<index_t, 2>>& link, std::vector<LinkEntry>& ent,
                     std::vector<unsigned char>& seen) {
  link.resize(d);
  ent.resize(2 * d);
  for (std::size_t j = 0; j < d; ++j) {
    const index_t* t = &tri[3 * std::size_t{faces[j]}];
    const int k = t[0] == v ? 0 : (t[1] == v ? 1 : 2);
    link[j] = {t[(k + 1) % 3], t[(k + 2) % 3]};
    ent[2 * j] = {link[j][0], static_cast<index_t>(j)};
    ent[2 * j + 1] = {link[j][1], static_cast<index_t>(j)};
  }
  std::sort(ent.begin(), ent.end());
  std::size_t ends = 0;
  index_t start = ent[0].vertex;
  for (std::size_t i = 0; i < ent.size();) {
    std::size_t r = i + 1;
    while (r < ent.size() && ent[r].vertex == ent[i].vertex) ++r;
    if (r - i > 2) return false;  // three faces around one edge at v
    if (r - i == 1) {
      if (ends == 0) start = ent[i].vertex;
      ++ends;
    }
    i = r;
  }
  if (ends != 0 && ends != 2) return false;
  // Walk the path/cycle from `start`; it must cover every link edge.
  seen.assign(d, 0);
  std::size_t walked = 0;
  index_t u = start;
  index_t prev = invalid_index;
  for (;;) {
    const auto it = std::lower_bound(ent.begin(), ent.end(), LinkEntry{u, 0});
    index_t next = invalid_index;
    for (auto e = it; e != ent.end() && e->vertex == u; ++e)
      if (e->edge != prev) { next = e->edge; break; }
    if (next == invalid_index || seen[next]) break;
    seen[next] = 1;
    ++walked;
    u = link[next][0] == u ? link[next][1] : link[next][0];
    prev = next;
  }
  return walked == d;
}

}  // namespace
}  // namespace detail

MeshTopology mesh_topology(const TriangleMesh& mesh) {
  using namespace detail;
  const std::vector<index_t>& tri = mesh.triangles;
  if (tri.size() % 3 != 0)
    throw Error(ErrorCode::invalid_argument, "mesh_topology: triangle index array size " + std::to_string(tri.size()) +
                                                 " is not a multiple of 3");
  if (mesh.vertices.size() % 3 != 0)
    throw Error(ErrorCode::invalid_argument, "mesh_topology: vertex coordinate array size " +
                                                 std::to_string(mesh.vertices.size()) + " is not a multiple of 3");
  const std::size_t nv = mesh.vertex_count();
  const std::size_t nf = mesh.triangle_count();
  if (nv >= invalid_index || 3 * nf >= invalid_index)
    throw Error(ErrorCode::resource, "mesh_topology: mesh exceeds 32-bit vertex or half-edge indices");
  for (std::size_t i = 0; i < tri.size(); ++i)
    if (tri[i] >= nv)
      throw Error(ErrorCode::invalid_argument, "mesh_topology: triangle " + std::to_string(i / 3) + " references vertex " +
                                                   std::to_string(tri[i]) + " but the mesh has " + std::to_string(nv) +
                                                   " vertices");

  MeshTopology out;
  out.vertices = nv;
  out.faces = nf;

  // --- per-face classification (parallel, one byte per face) ---
  // 0: proper face, 1: zero-area proper face, 2: repeated index (excluded from the complex).
  std::vector<unsigned char> kind(nf, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nf, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t f = r.begin(); f != r.end(); ++f) {
      const index_t a = tri[3 * f], b = tri[3 * f + 1], c = tri[3 * f + 2];
      if (a == b || b == c || a == c) kind[f] = 2;
      else if (zero_area(mesh, a, b, c)) kind[f] = 1;
    }
  });
  std::size_t proper_faces = 0;
  for (std::size_t f = 0; f < nf; ++f) {
    if (kind[f] != 0) ++out.degenerate_faces;
    if (kind[f] != 2) ++proper_faces;
  }

  // --- duplicate faces: sort the sorted index triples ---
  {
    std::vector<std::array<index_t, 3>> keys(nf);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nf, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t f = r.begin(); f != r.end(); ++f) {
        std::array<index_t, 3> k{tri[3 * f], tri[3 * f + 1], tri[3 * f + 2]};
        std::sort(k.begin(), k.end());
        keys[f] = k;
      }
    });
    // Keys carry no payload, so equal keys are indistinguishable and the sorted array is unique.
    tbb::parallel_sort(keys.begin(), keys.end());
    for (std::size_t i = 1; i < nf; ++i)
      if (keys[i] == keys[i - 1]) ++out.duplicate_faces;
  }

  // --- edge table: half-edges bucketed by their smaller endpoint (counting sort) ---
  std::vector<index_t> bucket(nv + 1, 0);
  for (std::size_t f = 0; f < nf; ++f) {
    if (kind[f] == 2) continue;
    for (int k = 0; k < 3; ++k) {
      const index_t u = tri[3 * f + k], w = tri[3 * f + (k + 1) % 3];
      ++bucket[std::min(u, w) + 1];
    }
  }
  for (std::size_t v = 0; v < nv; ++v) bucket[v + 1] += bucket[v];
  const std::size_t nh = bucket[nv];
  std::vector<EdgeEntry> ent(nh);
  {
    std::vector<index_t> fill(bucket.begin(), bucket.end() - 1);
    for (std::size_t f = 0; f < nf; ++f) {
      if (kind[f] == 2) continue;
      for (int k = 0; k < 3; ++k) {
        const index_t u = tri[3 * f + k], w = tri[3 * f + (k + 1) % 3];
        ent[fill[std::min(u, w)]++] = {std::max(u, w), static_cast<index_t>(3 * f + k)};
      }
    }
  }
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nv, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t v = r.begin(); v != r.end(); ++v)
      std::sort(ent.begin() + bucket[v], ent.begin() + bucket[v + 1], [](const EdgeEntry& x, const EdgeEntry& y) {
        return x.hi != y.hi ? x.hi < y.hi : x.hid < y.hid;
      });
  });
  // Edges are maximal runs of equal (lo, hi); edge_begin[e] .. edge_begin[e + 1] are its half-edges.
  std::vector<index_t> edge_begin;
  edge_begin.reserve(nh / 2 + 2);
  std::vector<index_t> edge_lo;
  edge_lo.reserve(nh / 2 + 1);
  std::vector<index_t> he_edge(3 * nf, invalid_index);
  for (std::size_t v = 0; v < nv; ++v) {
    for (index_t i = bucket[v]; i < bucket[v + 1]; ++i) {
      if (i == bucket[v] || ent[i].hi != ent[i - 1].hi) {
        edge_begin.push_back(i);
        edge_lo.push_back(static_cast<index_t>(v));
      }
      he_edge[ent[i].hid] = static_cast<index_t>(edge_begin.size() - 1);
    }
  }
  const std::size_t ne = edge_begin.size();
  edge_begin.push_back(static_cast<index_t>(nh));
  out.edges = ne;
  auto edge_count = [&](std::size_t e) { return std::size_t{edge_begin[e + 1]} - edge_begin[e]; };
  auto he_origin = [&](index_t h) { return tri[h]; };
  auto he_target = [&](index_t h) { return tri[3 * (h / 3) + (h % 3 + 1) % 3]; };

  // --- vertex components ---
  UnionFind vuf(nv);
  std::vector<unsigned char> used(nv, 0);
  for (std::size_t f = 0; f < nf; ++f) {
    if (kind[f] == 2) continue;
    vuf.unite(tri[3 * f], tri[3 * f + 1]);
    vuf.unite(tri[3 * f], tri[3 * f + 2]);
    used[tri[3 * f]] = used[tri[3 * f + 1]] = used[tri[3 * f + 2]] = 1;
  }
  std::vector<index_t> comp_of_root(nv, invalid_index);
  std::size_t used_vertices = 0;
  for (std::size_t v = 0; v < nv; ++v) {
    if (!used[v]) continue;
    ++used_vertices;
    const index_t r = vuf.find(static_cast<index_t>(v));
    if (comp_of_root[r] == invalid_index) comp_of_root[r] = static_cast<index_t>(out.components++);
  }
  out.isolated_vertices = nv - used_vertices;
  out.euler_characteristic =
      static_cast<std::int64_t>(used_vertices) - static_cast<std::int64_t>(ne) + static_cast<std::int64_t>(proper_faces);

  // --- edges: boundary, non-manifold, orientation ---
  std::vector<unsigned char> comp_bad(out.components, 0);
  ParityUnionFind puf(nf);
  bool coherent = true;
  for (std::size_t e = 0; e < ne; ++e) {
    const std::size_t c = edge_count(e);
    if (c == 1) ++out.boundary_edges;
    else if (c > 2) {
      ++out.non_manifold_edges;
      comp_bad[comp_of_root[vuf.find(edge_lo[e])]] = 1;
    } else {
      const index_t h1 = ent[edge_begin[e]].hid, h2 = ent[edge_begin[e] + 1].hid;
      // Same direction: the two faces need opposite flips to agree.
      const bool same = he_origin(h1) == he_origin(h2);
      if (same) coherent = false;
      puf.relate(h1 / 3, h2 / 3, same ? 1 : 0);
    }
  }
  for (std::size_t f = 0; f < nf; ++f) {
    if (kind[f] == 2) continue;
    if (puf.conflict_of(static_cast<index_t>(f))) comp_bad[comp_of_root[vuf.find(tri[3 * f])]] = 1;
  }
  for (unsigned char b : comp_bad) out.non_orientable_components += b;
  out.orientable = out.non_orientable_components == 0;
  out.consistently_oriented = out.orientable && coherent;

  // --- vertex -> incident proper faces (CSR, faces ascending) ---
  std::vector<index_t> vf_begin(nv + 1, 0);
  for (std::size_t f = 0; f < nf; ++f)
    if (kind[f] != 2)
      for (int k = 0; k < 3; ++k) ++vf_begin[tri[3 * f + k] + 1];
  for (std::size_t v = 0; v < nv; ++v) vf_begin[v + 1] += vf_begin[v];
  std::vector<index_t> vf(vf_begin[nv]);
  {
    std::vector<index_t> fill(vf_begin.begin(), vf_begin.end() - 1);
    for (std::size_t f = 0; f < nf; ++f)
      if (kind[f] != 2)
        for (int k = 0; k < 3; ++k) vf[fill[tri[3 * f + k]]++] = static_cast<index_t>(f);
  }

  // --- non-manifold vertices (parallel; scratch buffers reused within a range) ---
  std::vector<unsigned char> bad_vertex(nv, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nv, 2048), [&](const tbb::blocked_range<std::size_t>& r) {
    std::vector<std::array<index_t, 2>> link;
    std::vector<LinkEntry> lent;
    std::vector<unsigned char> seen;
    for (std::size_t v = r.begin(); v != r.end(); ++v) {
      const std::size_t d = vf_begin[v + 1] - vf_begin[v];
      if (d == 0) continue;
      if (!fan_is_manifold(tri, static_cast<index_t>(v), vf.data() + vf_begin[v], d, link, lent, seen)) bad_vertex[v] = 1;
    }
  });
  for (unsigned char b : bad_vertex) out.non_manifold_vertices += b;

  // --- boundary curves ---
  if (out.boundary_edges > 0) {
    // vertex -> boundary edges (CSR, edge ids ascending)
    std::vector<index_t> vb_begin(nv + 1, 0);
    for (std::size_t e = 0; e < ne; ++e)
      if (edge_count(e) == 1) {
        const index_t h = ent[edge_begin[e]].hid;
        ++vb_begin[he_origin(h) + 1];
        ++vb_begin[he_target(h) + 1];
      }
    for (std::size_t v = 0; v < nv; ++v) vb_begin[v + 1] += vb_begin[v];
    std::vector<index_t> vb(vb_begin[nv]);
    {
      std::vector<index_t> fill(vb_begin.begin(), vb_begin.end() - 1);
      for (std::size_t e = 0; e < ne; ++e)
        if (edge_count(e) == 1) {
          const index_t h = ent[edge_begin[e]].hid;
          vb[fill[he_origin(h)]++] = static_cast<index_t>(e);
          vb[fill[he_target(h)]++] = static_cast<index_t>(e);
        }
    }
    std::vector<unsigned char> done(ne, 0);
    // The half-edge of face f that joins v and x (either direction).
    auto face_edge = [&](index_t f, index_t v, index_t x) -> index_t {
      for (int k = 0; k < 3; ++k) {
        const index_t h = 3 * f + static_cast<index_t>(k);
        const index_t a = he_origin(h), b = he_target(h);
        if ((a == v && b == x) || (a == x && b == v)) return he_edge[h];
      }
      return invalid_index;
    };
    // From boundary edge e (face f) at vertex v, turn through the fan to the next boundary edge.
    auto turn = [&](index_t v, index_t e, index_t f) -> index_t {
      const std::size_t limit = vf_begin[v + 1] - vf_begin[v] + 1;
      for (std::size_t step = 0; step < limit; ++step) {
        const index_t* t = &tri[3 * std::size_t{f}];
        const index_t h0 = ent[edge_begin[e]].hid;
        const index_t other = he_origin(h0) == v ? he_target(h0) : he_origin(h0);
        index_t x = invalid_index;
        for (int k = 0; k < 3; ++k)
          if (t[k] != v && t[k] != other) x = t[k];
        const index_t e2 = face_edge(f, v, x);
        const std::size_t c = edge_count(e2);
        if (c == 1) return e2;
        if (c > 2) return invalid_index;
        const index_t g1 = ent[edge_begin[e2]].hid / 3, g2 = ent[edge_begin[e2] + 1].hid / 3;
        f = g1 == f ? g2 : g1;
        e = e2;
      }
      return invalid_index;
    };
    for (std::size_t e0 = 0; e0 < ne; ++e0) {
      if (edge_count(e0) != 1 || done[e0]) continue;
      std::vector<index_t> curve;
      const index_t h0 = ent[edge_begin[e0]].hid;
      const index_t start = he_origin(h0);
      curve.push_back(start);
      done[e0] = 1;
      index_t e = static_cast<index_t>(e0);
      index_t v = he_target(h0);
      bool closed = false;
      for (;;) {
        const index_t f = ent[edge_begin[e]].hid / 3;
        index_t next = turn(v, e, f);
        if (next == e0 && v == start) {
          closed = true;
          break;
        }
        if (next == invalid_index || done[next]) {
          next = invalid_index;
          for (index_t i = vb_begin[v]; i < vb_begin[v + 1]; ++i)
            if (!done[vb[i]]) { next = vb[i]; break; }
        }
        if (next == invalid_index) {
          closed = v == start;
          if (!closed) curve.push_back(v);
          break;
        }
        curve.push_back(v);
        done[next] = 1;
        const index_t hn = ent[edge_begin[next]].hid;
        v = he_origin(hn) == v ? he_target(hn) : he_origin(hn);
        e = next;
      }
      if (closed) ++out.boundary_loops; else ++out.open_boundary_chains;
      out.boundary_curves.push_back(std::move(curve));
      out.boundary_curve_closed.push_back(closed);
    }
  }
  return out;
}

}  // namespace lfsrecon
