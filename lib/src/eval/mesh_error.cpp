// Point-to-mesh distance (closest point on a triangle by Voronoi-region classification of the
// query against the corners and edges, then a BVH with nearest-child-first traversal), mesh
// samplers with counter-based randomness, summary statistics and the mean nearest-neighbour
// spacing. All parallel loops write into per-index slots, so results are thread-count independent.
#include "lfsrecon/eval/mesh_error.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>
#include <utility>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/knn/knn.hpp"

namespace lfsrecon {
namespace detail {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Leaves of at most 4 triangles: small enough that the box test prunes well, large enough that
// the node array stays a fraction of the corner array.
constexpr std::size_t kLeafSize = 4;

Eigen::Vector3d closest_on_segment(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  if (!(len2 > 0)) return a;
  const double t = std::clamp((p - a).dot(ab) / len2, 0.0, 1.0);
  return a + t * ab;
}

Eigen::Vector3d closest_on_degenerate(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                      const Eigen::Vector3d& c) {
  const Eigen::Vector3d q[3] = {closest_on_segment(p, a, b), closest_on_segment(p, b, c), closest_on_segment(p, c, a)};
  int best = 0;
  double bd = (q[0] - p).squaredNorm();
  for (int i = 1; i < 3; ++i) {
    const double d = (q[i] - p).squaredNorm();
    if (d < bd) { bd = d; best = i; }
  }
  return q[best];
}

Eigen::Vector3d closest_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                    const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a;
  // Region tests use dot products of the edge vectors with p - corner; each region's parameter
  // has a denominator that is a squared length (or |ab x ac|^2), positive unless degenerate.
  const Eigen::Vector3d ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double den = d1 - d3;
    if (!(den > 0)) return closest_on_degenerate(p, a, b, c);
    return a + (d1 / den) * ab;
  }
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double den = d2 - d6;
    if (!(den > 0)) return closest_on_degenerate(p, a, b, c);
    return a + (d2 / den) * ac;
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double den = (d4 - d3) + (d5 - d6);
    if (!(den > 0)) return closest_on_degenerate(p, a, b, c);
    return b + ((d4 - d3) / den) * (c - b);
  }
  const double den = va + vb + vc;
  if (!(den > 0)) return closest_on_degenerate(p, a, b, c);
  const double v = vb / den, w = vc / den;
  return a + v * ab + w * ac;
}

// Number of nodes of the median-split tree over n triangles, for n and n + 1 at once:
// f(n) = 1 for n <= L, else 1 + f(floor(n/2)) + f(ceil(n/2)); both halves of m and m + 1 lie in
// {k, k + 1} with k = floor(m/2), so one recursion level per halving suffices.
std::pair<std::size_t, std::size_t> node_counts(std::size_t m) {
  if (m + 1 <= kLeafSize) return {1, 1};
  const std::size_t k = m / 2;
  const auto [fk, fk1] = node_counts(k);
  if (m % 2 == 0) return {m <= kLeafSize ? 1 : 1 + 2 * fk, 1 + fk + fk1};
  return {m <= kLeafSize ? 1 : 1 + fk + fk1, 1 + 2 * fk1};
}
std::size_t node_count(std::size_t n) { return node_counts(n).first; }

double box_dist2(const double* lo, const double* hi, const Eigen::Vector3d& p) {
  double s = 0;
  for (int d = 0; d < 3; ++d) {
    const double e = std::max({lo[d] - p[d], 0.0, p[d] - hi[d]});
    s += e * e;
  }
  return s;
}

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}
// Uniform in [0, 1) from the 53 high bits of a hash of (seed, stream).
double unit_random(std::uint64_t seed, std::uint64_t stream) {
  const std::uint64_t h = splitmix64(splitmix64(seed) ^ stream);
  return static_cast<double>(h >> 11) * 0x1.0p-53;
}

Eigen::Vector3d vertex(const TriangleMesh& m, index_t v) {
  return {m.vertices[3 * std::size_t{v}], m.vertices[3 * std::size_t{v} + 1], m.vertices[3 * std::size_t{v} + 2]};
}

void check_indices(const TriangleMesh& mesh, const char* who) {
  const std::size_t nv = mesh.vertex_count();
  if (mesh.triangles.size() % 3 != 0)
    throw Error(ErrorCode::invalid_argument, std::string(who) + ": triangle index array size is not a multiple of 3");
  for (std::size_t i = 0; i < mesh.triangles.size(); ++i)
    if (mesh.triangles[i] >= nv)
      throw Error(ErrorCode::invalid_argument, std::string(who) + ": triangle " + std::to_string(i / 3) +
                                                   " references vertex " + std::to_string(mesh.triangles[i]) +
                                                   " but the mesh has " + std::to_string(nv) + " vertices");
}

}  // namespace
}  // namespace detail

double point_triangle_distance2(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                const Eigen::Vector3d& c, Eigen::Vector3d* closest) {
  const Eigen::Vector3d q = detail::closest_on_triangle(p, a, b, c);
  if (closest) *closest = q;
  return (q - p).squaredNorm();
}

TriangleBvh::TriangleBvh(const TriangleMesh& mesh) {
  detail::check_indices(mesh, "TriangleBvh");
  for (std::size_t i = 0; i < mesh.vertices.size(); ++i)
    if (!std::isfinite(mesh.vertices[i]))
      throw Error(ErrorCode::invalid_argument,
                  "TriangleBvh: vertex " + std::to_string(i / 3) + " has a non-finite coordinate");
  const std::size_t nf = mesh.triangle_count();
  if (nf >= invalid_index) throw Error(ErrorCode::resource, "TriangleBvh: more than 2^32 - 1 triangles");
  if (nf == 0) return;
  std::vector<BuildPrim> work(nf);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nf, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t f = r.begin(); f != r.end(); ++f) {
      BuildPrim& b = work[f];
      const Eigen::Vector3d c = (detail::vertex(mesh, mesh.triangles[3 * f]) + detail::vertex(mesh, mesh.triangles[3 * f + 1]) +
                                 detail::vertex(mesh, mesh.triangles[3 * f + 2])) / 3.0;
      for (int d = 0; d < 3; ++d) b.c[d] = c[d];
      b.id = static_cast<index_t>(f);
    }
  });
  nodes_.resize(detail::node_count(nf));
  build(mesh, 0, work.data(), 0, nf);
  // Corners stored in leaf order, so a leaf reads one contiguous block.
  prim_.resize(nf);
  corners_.resize(9 * nf);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nf, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t s = r.begin(); s != r.end(); ++s) {
      prim_[s] = work[s].id;
      for (int k = 0; k < 3; ++k)
        for (int d = 0; d < 3; ++d)
          corners_[9 * s + 3 * k + d] = mesh.vertices[3 * std::size_t{mesh.triangles[3 * std::size_t{work[s].id} + k]} + d];
    }
  });
}

void TriangleBvh::build(const TriangleMesh& mesh, std::size_t node, BuildPrim* base, std::size_t begin, std::size_t n) {
  Node& nd = nodes_[node];
  BuildPrim* prims = base + begin;
  if (n <= detail::kLeafSize) {
    for (int d = 0; d < 3; ++d) {
      nd.lo[d] = detail::kInf;
      nd.hi[d] = -detail::kInf;
    }
    for (std::size_t s = 0; s < n; ++s)
      for (int k = 0; k < 3; ++k) {
        const double* c = &mesh.vertices[3 * std::size_t{mesh.triangles[3 * std::size_t{prims[s].id} + k]}];
        for (int d = 0; d < 3; ++d) {
          nd.lo[d] = std::min(nd.lo[d], c[d]);
          nd.hi[d] = std::max(nd.hi[d], c[d]);
        }
      }
    nd.first = static_cast<index_t>(begin);
    nd.count = static_cast<index_t>(n);
    return;
  }
  double clo[3] = {detail::kInf, detail::kInf, detail::kInf}, chi[3] = {-detail::kInf, -detail::kInf, -detail::kInf};
  for (std::size_t s = 0; s < n; ++s)
    for (int d = 0; d < 3; ++d) {
      clo[d] = std::min(clo[d], prims[s].c[d]);
      chi[d] = std::max(chi[d], prims[s].c[d]);
    }
  int axis = 0;
  for (int d = 1; d < 3; ++d)
    if (chi[d] - clo[d] > chi[axis] - clo[axis]) axis = d;
  const std::size_t half = n / 2;
  // Ties in the centroid coordinate are broken by triangle id so the split is a pure function of
  // the input, whatever nth_element's internal order.
  std::nth_element(prims, prims + half, prims + n, [axis](const BuildPrim& x, const BuildPrim& y) {
    return x.c[axis] != y.c[axis] ? x.c[axis] < y.c[axis] : x.id < y.id;
  });
  const std::size_t left = node + 1;
  const std::size_t right = left + detail::node_count(half);
  if (n > 8192) {
    tbb::parallel_invoke([&] { build(mesh, left, base, begin, half); }, [&] { build(mesh, right, base, begin + half, n - half); });
  } else {
    build(mesh, left, base, begin, half);
    build(mesh, right, base, begin + half, n - half);
  }
  // Bounds bottom-up: one pass over the corners in total instead of one per level.
  for (int d = 0; d < 3; ++d) {
    nd.lo[d] = std::min(nodes_[left].lo[d], nodes_[right].lo[d]);
    nd.hi[d] = std::max(nodes_[left].hi[d], nodes_[right].hi[d]);
  }
  nd.first = static_cast<index_t>(right);
  nd.count = 0;
}

TriangleBvh::Hit TriangleBvh::closest(const Eigen::Vector3d& p) const {
  Hit hit;
  hit.dist2 = detail::kInf;
  if (nodes_.empty()) return hit;
  // Depth of a median-split tree is about log2(F / 4) + 1, far below 64 for 32-bit indices.
  struct Entry {
    std::size_t node;
    double d2;  // box distance, kept so a popped node is rejected without recomputing it
  };
  Entry stack[64];
  std::size_t top = 0;
  stack[top++] = {0, detail::box_dist2(nodes_[0].lo, nodes_[0].hi, p)};
  while (top > 0) {
    const Entry e = stack[--top];
    // Strict '>' keeps boxes at exactly the best distance, so equal-distance triangles with
    // smaller ids are still seen and the tie rule holds.
    if (e.d2 > hit.dist2) continue;
    const Node& nd = nodes_[e.node];
    if (nd.count > 0) {
      for (std::size_t s = nd.first; s < std::size_t{nd.first} + nd.count; ++s) {
        const double* c = &corners_[9 * s];
        const Eigen::Vector3d a(c[0], c[1], c[2]), b(c[3], c[4], c[5]), cc(c[6], c[7], c[8]);
        Eigen::Vector3d q;
        const double d2 = point_triangle_distance2(p, a, b, cc, &q);
        if (d2 < hit.dist2 || (d2 == hit.dist2 && prim_[s] < hit.triangle)) {
          hit.dist2 = d2;
          hit.triangle = prim_[s];
          hit.point = q;
        }
      }
      continue;
    }
    const std::size_t l = e.node + 1, r = nd.first;
    const double dl = detail::box_dist2(nodes_[l].lo, nodes_[l].hi, p);
    const double dr = detail::box_dist2(nodes_[r].lo, nodes_[r].hi, p);
    // Push the farther child first so the nearer one is searched first and tightens the bound.
    if (dl <= dr) {
      if (dr <= hit.dist2) stack[top++] = {r, dr};
      if (dl <= hit.dist2) stack[top++] = {l, dl};
    } else {
      if (dl <= hit.dist2) stack[top++] = {l, dl};
      if (dr <= hit.dist2) stack[top++] = {r, dr};
    }
  }
  return hit;
}

std::vector<double> TriangleBvh::distances(const PointView& points) const {
  std::vector<double> out(points.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, points.size(), 512), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) out[i] = std::sqrt(closest(points.point(i)).dist2);
  });
  return out;
}

ErrorStats error_stats(std::span<const double> values) {
  ErrorStats s;
  s.count = values.size();
  if (values.empty()) {
    s.max = s.p99 = s.mean = detail::kNaN;
    return s;
  }
  std::vector<double> v(values.begin(), values.end());
  double sum = 0;
  for (double x : v) sum += x;  // sequential: the mean must not depend on the thread count
  s.mean = sum / static_cast<double>(v.size());
  s.max = *std::max_element(v.begin(), v.end());
  // Nearest rank: the smallest value with at least 99% of the values at or below it.
  const std::size_t rank = static_cast<std::size_t>(std::ceil(0.99 * static_cast<double>(v.size())));
  const std::size_t k = std::max<std::size_t>(rank, 1) - 1;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  s.p99 = v[k];
  return s;
}

std::vector<double> sample_mesh_barycentric(const TriangleMesh& mesh, int order) {
  detail::check_indices(mesh, "sample_mesh_barycentric");
  const int m = std::max(order, 1);
  // Barycentric grid (i, j, m - i - j) / m without the three corners, plus the centroid when the
  // grid misses it (m not a multiple of 3).
  std::vector<std::array<double, 3>> weights;
  for (int i = 0; i <= m; ++i)
    for (int j = 0; i + j <= m; ++j) {
      const int k = m - i - j;
      if (i == m || j == m || k == m) continue;
      weights.push_back({static_cast<double>(i) / m, static_cast<double>(j) / m, static_cast<double>(k) / m});
    }
  if (m % 3 != 0) weights.push_back({1.0 / 3, 1.0 / 3, 1.0 / 3});
  std::vector<unsigned char> used(mesh.vertex_count(), 0);
  for (index_t v : mesh.triangles) used[v] = 1;
  std::vector<double> out;
  const std::size_t nused = static_cast<std::size_t>(std::count(used.begin(), used.end(), 1));
  const std::size_t nf = mesh.triangle_count(), per = weights.size();
  out.resize(3 * (nused + per * nf));
  std::size_t o = 0;
  for (std::size_t v = 0; v < used.size(); ++v)
    if (used[v])
      for (int d = 0; d < 3; ++d) out[o++] = mesh.vertices[3 * v + d];
  const std::size_t base = o;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nf, 2048), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t f = r.begin(); f != r.end(); ++f) {
      const Eigen::Vector3d a = detail::vertex(mesh, mesh.triangles[3 * f]);
      const Eigen::Vector3d b = detail::vertex(mesh, mesh.triangles[3 * f + 1]);
      const Eigen::Vector3d c = detail::vertex(mesh, mesh.triangles[3 * f + 2]);
      for (std::size_t s = 0; s < per; ++s) {
        const auto& w = weights[s];
        const Eigen::Vector3d q = w[0] * a + w[1] * b + w[2] * c;
        for (int d = 0; d < 3; ++d) out[base + 3 * (f * per + s) + d] = q[d];
      }
    }
  });
  return out;
}

double mesh_area(const TriangleMesh& mesh) {
  detail::check_indices(mesh, "mesh_area");
  double total = 0;
  for (std::size_t f = 0; f < mesh.triangle_count(); ++f) {
    const Eigen::Vector3d a = detail::vertex(mesh, mesh.triangles[3 * f]);
    const Eigen::Vector3d b = detail::vertex(mesh, mesh.triangles[3 * f + 1]);
    const Eigen::Vector3d c = detail::vertex(mesh, mesh.triangles[3 * f + 2]);
    total += 0.5 * (b - a).cross(c - a).norm();
  }
  return total;
}

std::vector<double> sample_mesh_uniform(const TriangleMesh& mesh, std::size_t count, std::uint64_t seed) {
  detail::check_indices(mesh, "sample_mesh_uniform");
  const std::size_t nf = mesh.triangle_count();
  std::vector<double> cum(nf + 1, 0.0);
  for (std::size_t f = 0; f < nf; ++f) {
    const Eigen::Vector3d a = detail::vertex(mesh, mesh.triangles[3 * f]);
    const Eigen::Vector3d b = detail::vertex(mesh, mesh.triangles[3 * f + 1]);
    const Eigen::Vector3d c = detail::vertex(mesh, mesh.triangles[3 * f + 2]);
    cum[f + 1] = cum[f] + 0.5 * (b - a).cross(c - a).norm();
  }
  const double total = cum[nf];
  std::vector<double> out;
  if (count == 0 || !(total > 0) || !std::isfinite(total)) return out;
  out.resize(3 * count);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, count, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    std::size_t f = 0;
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      // Jittered stratification of the cumulative area: every triangle gets close to its share
      // of samples, which matters for catching small holes by the maximum. t grows with i, so
      // after one binary search the triangle is found by walking forward; both give the last f
      // with cum[f] <= t, whatever the range split.
      const double t = (static_cast<double>(i) + detail::unit_random(seed, 3 * i)) / static_cast<double>(count) * total;
      if (i == r.begin()) {
        f = static_cast<std::size_t>(std::upper_bound(cum.begin(), cum.end(), t) - cum.begin());
        f = std::clamp<std::size_t>(f, 1, nf) - 1;
      } else {
        while (f + 1 < nf && cum[f + 1] <= t) ++f;
      }
      const double r1 = std::sqrt(detail::unit_random(seed, 3 * i + 1));
      const double r2 = detail::unit_random(seed, 3 * i + 2);
      const Eigen::Vector3d a = detail::vertex(mesh, mesh.triangles[3 * f]);
      const Eigen::Vector3d b = detail::vertex(mesh, mesh.triangles[3 * f + 1]);
      const Eigen::Vector3d c = detail::vertex(mesh, mesh.triangles[3 * f + 2]);
      const Eigen::Vector3d q = (1 - r1) * a + r1 * (1 - r2) * b + r1 * r2 * c;
      for (int d = 0; d < 3; ++d) out[3 * i + d] = q[d];
    }
  });
  return out;
}

double mean_nn_spacing(const PointView& points) {
  if (points.size() < 2) return detail::kNaN;
  KnnOptions opt;
  opt.k = 1;
  const KnnResult knn = all_knn(points, opt);
  double sum = 0;
  for (std::size_t i = 0; i < points.size(); ++i) sum += std::sqrt(knn.dist2[i]);
  return sum / static_cast<double>(points.size());
}

}  // namespace lfsrecon
