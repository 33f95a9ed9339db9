// Combinatorial tools on triangle lists (see mesh_ops.hpp).
#include "lfsrecon/faces/mesh_ops.hpp"

#include <algorithm>
#include <cstdint>
#include <deque>
#include <utility>

namespace lfsrecon {
namespace {

struct HalfEdge {
  std::uint64_t key;  // min << 32 | max
  index_t tri;
  std::uint32_t slot;  // edge slot: (t[slot], t[(slot+1)%3])
};

inline std::uint64_t edge_key(index_t a, index_t b) {
  return a < b ? (static_cast<std::uint64_t>(a) << 32) | b : (static_cast<std::uint64_t>(b) << 32) | a;
}

std::vector<HalfEdge> sorted_half_edges(std::span<const Triangle> tris) {
  std::vector<HalfEdge> he;
  he.reserve(tris.size() * 3);
  for (std::size_t t = 0; t < tris.size(); ++t)
    for (std::uint32_t k = 0; k < 3; ++k)
      he.push_back({edge_key(tris[t][k], tris[t][(k + 1) % 3]), static_cast<index_t>(t), k});
  std::sort(he.begin(), he.end(), [](const HalfEdge& a, const HalfEdge& b) {
    return a.key != b.key ? a.key < b.key : (a.tri != b.tri ? a.tri < b.tri : a.slot < b.slot);
  });
  return he;
}

// Vertex -> incident triangles (CSR) over vertex ids appearing in the list.
struct VertexStar {
  std::vector<std::size_t> off;
  std::vector<index_t> tri;
};

VertexStar vertex_star(std::span<const Triangle> tris) {
  index_t nv = 0;
  for (const auto& t : tris) nv = std::max({nv, static_cast<index_t>(t[0] + 1), static_cast<index_t>(t[1] + 1), static_cast<index_t>(t[2] + 1)});
  VertexStar s;
  s.off.assign(static_cast<std::size_t>(nv) + 1, 0);
  for (const auto& t : tris)
    for (int k = 0; k < 3; ++k) ++s.off[t[k] + 1];
  for (std::size_t v = 0; v < nv; ++v) s.off[v + 1] += s.off[v];
  s.tri.resize(s.off[nv]);
  std::vector<std::size_t> fill(s.off.begin(), s.off.end() - 1);
  for (std::size_t t = 0; t < tris.size(); ++t)
    for (int k = 0; k < 3; ++k) s.tri[fill[tris[t][k]]++] = static_cast<index_t>(t);
  return s;
}

// The two other vertices of triangle t seen from v.
inline std::pair<index_t, index_t> others(const Triangle& t, index_t v) {
  if (t[0] == v) return {t[1], t[2]};
  if (t[1] == v) return {t[2], t[0]};
  return {t[0], t[1]};
}

// Fans of vertex v: component label per incident triangle (triangles joined when they share an
// edge (v, x)); returns the number of fans and sets `bad_edge` when some (v, x) has > 2 triangles.
int fans_of(std::span<const Triangle> tris, std::span<const index_t> star, index_t v, std::vector<int>& label,
            bool& bad_edge) {
  const std::size_t k = star.size();
  label.resize(k);
  for (std::size_t i = 0; i < k; ++i) label[i] = static_cast<int>(i);
  auto find = [&](int x) {
    while (label[x] != x) x = label[x] = label[label[x]];
    return x;
  };
  bad_edge = false;
  for (std::size_t i = 0; i < k; ++i) {
    const auto [a1, b1] = others(tris[star[i]], v);
    int shared_a = 0, shared_b = 0;
    for (std::size_t j = 0; j < k; ++j) {
      if (j == i) continue;
      const auto [a2, b2] = others(tris[star[j]], v);
      const bool sa = a1 == a2 || a1 == b2, sb = b1 == a2 || b1 == b2;
      shared_a += sa;
      shared_b += sb;
      if (sa || sb) {
        const int ri = find(static_cast<int>(i)), rj = find(static_cast<int>(j));
        if (ri != rj) label[std::max(ri, rj)] = std::min(ri, rj);
      }
    }
    if (shared_a > 1 || shared_b > 1) bad_edge = true;
  }
  int fans = 0;
  for (std::size_t i = 0; i < k; ++i) {
    label[i] = find(static_cast<int>(i));
    fans += label[i] == static_cast<int>(i);
  }
  return fans;
}

}  // namespace

OrientationReport orient_triangles(std::span<Triangle> triangles) {
  OrientationReport rep;
  const std::size_t f = triangles.size();
  const std::vector<HalfEdge> he = sorted_half_edges(triangles);
  std::vector<std::array<index_t, 3>> nb(f, {invalid_index, invalid_index, invalid_index});
  for (std::size_t i = 0; i < he.size();) {
    std::size_t e = i;
    while (e < he.size() && he[e].key == he[i].key) ++e;
    if (e - i == 2) {
      nb[he[i].tri][he[i].slot] = he[i + 1].tri;
      nb[he[i + 1].tri][he[i + 1].slot] = he[i].tri;
    }
    i = e;
  }
  std::vector<unsigned char> seen(f, 0);
  std::deque<index_t> queue;
  auto dir = [&](index_t t, index_t a, index_t b) {  // +1 if t traverses a->b, -1 if b->a
    const Triangle& x = triangles[t];
    for (int k = 0; k < 3; ++k) {
      if (x[k] == a && x[(k + 1) % 3] == b) return 1;
      if (x[k] == b && x[(k + 1) % 3] == a) return -1;
    }
    return 0;
  };
  for (std::size_t s = 0; s < f; ++s) {
    if (seen[s]) continue;
    ++rep.components;
    bool bad = false;
    seen[s] = 1;
    queue.push_back(static_cast<index_t>(s));
    while (!queue.empty()) {
      const index_t t = queue.front();
      queue.pop_front();
      for (int k = 0; k < 3; ++k) {
        const index_t u = nb[t][k];
        if (u == invalid_index) continue;
        const index_t a = triangles[t][k], b = triangles[t][(k + 1) % 3];
        const int du = dir(u, a, b);
        if (!seen[u]) {
          if (du > 0) {
            // (u0,u1,u2) -> (u0,u2,u1): edge slots 0 and 2 trade places, slot 1 stays.
            std::swap(triangles[u][1], triangles[u][2]);
            std::swap(nb[u][0], nb[u][2]);
            ++rep.flipped;
          }
          seen[u] = 1;
          queue.push_back(u);
        } else if (du > 0) {
          bad = true;
        }
      }
    }
    rep.non_orientable_components += bad;
  }
  return rep;
}

std::vector<std::vector<index_t>> boundary_loops(std::span<const Triangle> triangles) {
  const std::vector<HalfEdge> he = sorted_half_edges(triangles);
  std::vector<std::pair<index_t, index_t>> darts;  // both directions of every boundary edge
  for (std::size_t i = 0; i < he.size();) {
    std::size_t e = i;
    while (e < he.size() && he[e].key == he[i].key) ++e;
    if (e - i == 1) {
      const index_t a = static_cast<index_t>(he[i].key >> 32), b = static_cast<index_t>(he[i].key & 0xffffffffu);
      darts.emplace_back(a, b);
      darts.emplace_back(b, a);
    }
    i = e;
  }
  std::sort(darts.begin(), darts.end());
  std::vector<unsigned char> used(darts.size(), 0);  // indexed by dart; both darts marked together
  auto find_dart = [&](index_t a, index_t b) {
    return static_cast<std::size_t>(std::lower_bound(darts.begin(), darts.end(), std::make_pair(a, b)) - darts.begin());
  };
  auto mark = [&](std::size_t d) {
    used[d] = 1;
    used[find_dart(darts[d].second, darts[d].first)] = 1;
  };
  std::vector<std::vector<index_t>> loops;
  for (std::size_t d0 = 0; d0 < darts.size(); ++d0) {
    if (used[d0]) continue;
    const index_t start = darts[d0].first;
    std::vector<index_t> loop{start};
    mark(d0);
    index_t cur = darts[d0].second;
    while (cur != start) {
      loop.push_back(cur);
      std::size_t d = find_dart(cur, 0);
      while (d < darts.size() && darts[d].first == cur && used[d]) ++d;
      if (d >= darts.size() || darts[d].first != cur) break;  // open chain (non-manifold input)
      mark(d);
      cur = darts[d].second;
    }
    loops.push_back(std::move(loop));
  }
  return loops;
}

std::size_t count_non_manifold_vertices(std::span<const Triangle> triangles) {
  const VertexStar s = vertex_star(triangles);
  std::vector<int> label;
  std::size_t bad = 0;
  for (std::size_t v = 0; v + 1 < s.off.size(); ++v) {
    if (s.off[v] == s.off[v + 1]) continue;
    bool bad_edge = false;
    const int fans = fans_of(triangles, {s.tri.data() + s.off[v], s.off[v + 1] - s.off[v]}, static_cast<index_t>(v),
                             label, bad_edge);
    bad += fans != 1 || bad_edge;
  }
  return bad;
}

std::size_t remove_pinches(std::vector<Triangle>& triangles) {
  std::size_t removed = 0;
  std::vector<int> label;
  std::vector<std::size_t> count;
  for (;;) {
    const VertexStar s = vertex_star(triangles);
    std::vector<unsigned char> kill(triangles.size(), 0);
    bool any = false;
    for (std::size_t v = 0; v + 1 < s.off.size(); ++v) {
      const std::size_t k = s.off[v + 1] - s.off[v];
      if (k == 0) continue;
      const std::span<const index_t> star{s.tri.data() + s.off[v], k};
      bool bad_edge = false;
      const int fans = fans_of(triangles, star, static_cast<index_t>(v), label, bad_edge);
      if (fans > 1) {
        count.assign(k, 0);
        for (std::size_t i = 0; i < k; ++i) ++count[label[i]];
        std::size_t best = 0;  // star is ascending: the first root with the largest count wins ties
        for (std::size_t i = 1; i < k; ++i)
          if (count[i] > count[best]) best = i;
        for (std::size_t i = 0; i < k; ++i)
          if (label[i] != static_cast<int>(best)) kill[star[i]] = 1, any = true;
      } else if (bad_edge) {
        // An edge (v, x) in > 2 triangles: keep the two lowest-index triangles on it.
        for (std::size_t i = 0; i < k; ++i) {
          const auto [a, b] = others(triangles[star[i]], static_cast<index_t>(v));
          for (const index_t x : {a, b}) {
            int before = 0;
            for (std::size_t j = 0; j < i; ++j) {
              const auto [a2, b2] = others(triangles[star[j]], static_cast<index_t>(v));
              before += (a2 == x || b2 == x) && !kill[star[j]];
            }
            if (before >= 2) kill[star[i]] = 1, any = true;
          }
        }
      }
    }
    if (!any) break;
    std::size_t w = 0;
    for (std::size_t t = 0; t < triangles.size(); ++t)
      if (!kill[t]) triangles[w++] = triangles[t];
      else ++removed;
    triangles.resize(w);
  }
  return removed;
}

}  // namespace lfsrecon
