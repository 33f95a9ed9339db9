// evaluate_mesh: topology + points_used + one-sided errors in spacing units, and to_json.
// Matching for points_used is by sorted coordinate keys and binary search (no hashing, so no
// per-element allocation and a deterministic result). Parallel loops write per-index slots.
#include "lfsrecon/eval/evaluate.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <vector>

#include "analytic_reference.hpp"
#include "lfsrecon/core/error.hpp"

namespace lfsrecon {
namespace detail {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

using DoubleKey = std::array<std::uint64_t, 3>;
using FloatKey = std::array<std::uint32_t, 3>;

// Adding +0.0 turns -0.0 into +0.0, so the two zeros share one key.
DoubleKey double_key(double x, double y, double z) {
  return {std::bit_cast<std::uint64_t>(x + 0.0), std::bit_cast<std::uint64_t>(y + 0.0),
          std::bit_cast<std::uint64_t>(z + 0.0)};
}
FloatKey float_key(double x, double y, double z) {
  return {std::bit_cast<std::uint32_t>(static_cast<float>(x) + 0.0f), std::bit_cast<std::uint32_t>(static_cast<float>(y) + 0.0f),
          std::bit_cast<std::uint32_t>(static_cast<float>(z) + 0.0f)};
}
bool float_exact(double x) { return static_cast<double>(static_cast<float>(x)) == x; }

template <typename Key>
bool contains(const std::vector<Key>& sorted, const Key& k) {
  return std::binary_search(sorted.begin(), sorted.end(), k);
}

std::string fmt_double(double x) {
  if (!std::isfinite(x)) return "null";
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}

void append_stats(std::string& s, const std::optional<ErrorStats>& st) {
  if (!st) {
    s += "null";
    return;
  }
  s += "{\"max\":";
  s += fmt_double(st->max);
  s += ",\"p99\":";
  s += fmt_double(st->p99);
  s += ",\"mean\":";
  s += fmt_double(st->mean);
  s += '}';
}

ErrorStats scaled(ErrorStats s, double unit) {
  s.max /= unit;
  s.p99 /= unit;
  s.mean /= unit;
  return s;
}

std::size_t sample_count(const EvalOptions& o, double area, double unit) {
  const double want = std::ceil(o.surface_samples_per_unit_area * area / (unit * unit));
  const double lo = static_cast<double>(o.min_surface_samples);
  const double hi = static_cast<double>(std::max(o.max_surface_samples, o.min_surface_samples));
  const double n = std::isfinite(want) ? std::clamp(want, lo, hi) : lo;
  return static_cast<std::size_t>(n);
}

}  // namespace
}  // namespace detail

std::size_t count_points_used(const TriangleMesh& mesh, const PointView& points) {
  using namespace detail;
  // Only vertices some triangle references count: a mesh that keeps every input point as a
  // vertex (lfsrecon's own output does) must not score the unused ones.
  const std::size_t all_v = mesh.vertex_count();
  std::vector<unsigned char> referenced(all_v, 0);
  for (const index_t v : mesh.triangles)
    if (v < all_v) referenced[v] = 1;
  std::vector<index_t> used_v;
  for (std::size_t v = 0; v < all_v; ++v)
    if (referenced[v]) used_v.push_back(static_cast<index_t>(v));
  const std::size_t nv = used_v.size();
  std::vector<DoubleKey> exact(nv);
  std::vector<FloatKey> rounded_all(nv);
  std::vector<unsigned char> is_float(nv);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nv, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t j = r.begin(); j != r.end(); ++j) {
      const std::size_t v = used_v[j];
      const double x = mesh.vertices[3 * v], y = mesh.vertices[3 * v + 1], z = mesh.vertices[3 * v + 2];
      exact[j] = double_key(x, y, z);
      rounded_all[j] = float_key(x, y, z);
      is_float[j] = float_exact(x) && float_exact(y) && float_exact(z);
    }
  });
  std::vector<FloatKey> rounded_exact;
  for (std::size_t v = 0; v < nv; ++v)
    if (is_float[v]) rounded_exact.push_back(rounded_all[v]);
  // Sorting plain keys (no payload) gives the same array for any thread count.
  tbb::parallel_sort(exact.begin(), exact.end());
  tbb::parallel_sort(rounded_all.begin(), rounded_all.end());
  tbb::parallel_sort(rounded_exact.begin(), rounded_exact.end());
  std::vector<unsigned char> hit(points.size(), 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, points.size(), 2048), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const double x = points.coord(i, 0), y = points.coord(i, 1), z = points.coord(i, 2);
      if (std::isnan(x) || std::isnan(y) || std::isnan(z)) continue;
      if (contains(exact, double_key(x, y, z))) { hit[i] = 1; continue; }
      const FloatKey fk = float_key(x, y, z);
      const bool pf = float_exact(x) && float_exact(y) && float_exact(z);
      hit[i] = contains(pf ? rounded_all : rounded_exact, fk) ? 1 : 0;
    }
  });
  return static_cast<std::size_t>(std::count(hit.begin(), hit.end(), 1));
}

MeshEvaluation evaluate_mesh(const TriangleMesh& mesh, const EvalOptions& options) {
  using namespace detail;
  if (options.shape && options.reference_mesh)
    throw Error(ErrorCode::invalid_argument, "evaluate_mesh: give either an analytic shape or a reference mesh, not both");
  MeshEvaluation out;
  out.topology = mesh_topology(mesh);
  if (!options.points.empty())
    out.points_used = static_cast<double>(count_points_used(mesh, options.points)) / static_cast<double>(options.points.size());

  const bool have_reference = options.shape.has_value() || options.reference_mesh != nullptr;
  out.spacing = kNaN;
  if (!have_reference) return out;
  out.spacing = options.spacing > 0 ? options.spacing : mean_nn_spacing(options.points);
  if (!(out.spacing > 0) || !std::isfinite(out.spacing))
    throw Error(ErrorCode::invalid_argument,
                "evaluate_mesh: no error unit: the input points' mean nearest-neighbour spacing is " +
                    fmt_double(out.spacing) + " (need at least two distinct points, or set EvalOptions::spacing)");
  const double unit = out.spacing;

  // mesh -> surface
  const std::vector<double> on_mesh = sample_mesh_barycentric(mesh, options.mesh_sample_order);
  const std::size_t nm = on_mesh.size() / 3;
  std::vector<double> d_ms;
  // surface -> mesh
  std::vector<double> on_ref;
  if (options.shape) {
    const ShapeParams& shape = *options.shape;
    d_ms = distances_to_shape(shape, on_mesh.data(), nm);
    on_ref = sample_shape(shape, sample_count(options, shape_area(shape), unit), options.seed);
  } else {
    const TriangleMesh& ref = *options.reference_mesh;
    const TriangleBvh ref_bvh(ref);
    d_ms = ref_bvh.distances(PointView(on_mesh.data(), nm));
    on_ref = sample_mesh_uniform(ref, sample_count(options, mesh_area(ref), unit), options.seed);
    // The reference's own vertices are part of the dense sample (corners are where holes and
    // boundaries of the evaluated mesh usually show first).
    std::vector<unsigned char> used(ref.vertex_count(), 0);
    for (index_t v : ref.triangles) used[v] = 1;
    for (std::size_t v = 0; v < used.size(); ++v)
      if (used[v]) on_ref.insert(on_ref.end(), ref.vertices.begin() + 3 * v, ref.vertices.begin() + 3 * v + 3);
  }
  out.mesh_to_surface = scaled(error_stats(d_ms), unit);
  if (options.shape && surface_facts(*options.shape).orientable && out.topology.components == 1 &&
      out.topology.non_manifold_vertices == 0 && out.topology.consistently_oriented && mesh.triangle_count() > 0) {
    const ShapeParams& shape = *options.shape;
    const std::size_t nf = mesh.triangle_count();
    // (along, against) counts; faces with a zero or perpendicular normal count as neither.
    using Counts = std::pair<std::size_t, std::size_t>;
    const Counts counts = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, nf, 4096), Counts{0, 0},
        [&](const tbb::blocked_range<std::size_t>& b, Counts acc) {
          for (std::size_t f = b.begin(); f != b.end(); ++f) {
            Eigen::Vector3d v[3];
            for (int c = 0; c < 3; ++c) {
              const std::size_t i = mesh.triangles[3 * f + static_cast<std::size_t>(c)];
              v[c] = Eigen::Vector3d(mesh.vertices[3 * i], mesh.vertices[3 * i + 1], mesh.vertices[3 * i + 2]);
            }
            const Eigen::Vector3d centroid = (v[0] + v[1] + v[2]) / 3.0;
            const Eigen::Vector3d n = (v[1] - v[0]).cross(v[2] - v[0]);
            const double d = n.dot(surface_normal(shape, centroid));  // normal at the closest point
            acc.first += d > 0;
            acc.second += d < 0;
          }
          return acc;
        },
        [](Counts a, const Counts& b) { return Counts{a.first + b.first, a.second + b.second}; });
    out.folded_faces = std::min(counts.first, counts.second);
  }
  const TriangleBvh bvh(mesh);
  const std::vector<double> d_sm = bvh.distances(PointView(on_ref.data(), on_ref.size() / 3));
  out.surface_to_mesh = scaled(error_stats(d_sm), unit);
  return out;
}

std::string to_json(const MeshEvaluation& e) {
  using detail::fmt_double;
  const MeshTopology& t = e.topology;
  std::string s;
  s.reserve(512);
  auto key = [&](const char* k) {
    s += s.empty() ? "{\"" : ",\"";
    s += k;
    s += "\":";
  };
  auto num = [&](const char* k, std::size_t v) {
    key(k);
    s += std::to_string(v);
  };
  num("vertices", t.vertices);
  num("faces", t.faces);
  num("edges", t.edges);
  num("non_manifold_edges", t.non_manifold_edges);
  num("non_manifold_vertices", t.non_manifold_vertices);
  num("boundary_edges", t.boundary_edges);
  num("boundary_loops", t.boundary_loops);
  num("components", t.components);
  key("euler_characteristic");
  s += std::to_string(t.euler_characteristic);
  key("orientable");
  s += t.orientable ? "true" : "false";
  num("degenerate_faces", t.degenerate_faces);
  num("duplicate_faces", t.duplicate_faces);
  key("points_used");
  s += e.points_used ? fmt_double(*e.points_used) : std::string("null");
  key("mesh_to_surface");
  detail::append_stats(s, e.mesh_to_surface);
  key("surface_to_mesh");
  detail::append_stats(s, e.surface_to_mesh);
  key("folded_faces");
  s += e.folded_faces ? std::to_string(*e.folded_faces) : std::string("null");
  s += '}';
  return s;
}

}  // namespace lfsrecon
