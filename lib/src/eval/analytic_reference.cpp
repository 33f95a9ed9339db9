// The analytic-shape side of evaluate_mesh: distances through closest_point and a dense sample of
// the shape (area-uniform points on a fine triangulate_surface mesh plus its vertices, all
// projected by closest_point, so the sample lies on the true surface and is close to uniform by
// area). Parallel loops write per-index slots: thread-count independent.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "analytic_reference.hpp"
#include "lfsrecon/eval/mesh_error.hpp"
#include "lfsrecon/sample/surface_mesh.hpp"

namespace lfsrecon::detail {
namespace {

void project(const ShapeParams& shape, std::vector<double>& xyz) {
  const std::size_t n = xyz.size() / 3;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const Eigen::Vector3d q = closest_point(shape, Eigen::Vector3d(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]));
      for (int d = 0; d < 3; ++d) xyz[3 * i + d] = q[d];
    }
  });
}

}  // namespace

std::vector<double> distances_to_shape(const ShapeParams& shape_in, const double* xyz, std::size_t n) {
  const ShapeParams shape = normalized(shape_in);
  std::vector<double> out(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const Eigen::Vector3d x(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
      out[i] = (closest_point(shape, x) - x).norm();
    }
  });
  return out;
}

std::vector<double> sample_shape(const ShapeParams& shape_in, std::size_t count, std::uint64_t seed) {
  const ShapeParams shape = normalized(shape_in);
  // `resolution` is the step count across the shorter parameter direction, so the grid has
  // roughly 2-4 resolution^2 vertices: sqrt(count / 8) gives about count / 4 to count / 2 of them,
  // fine enough that chordal and true area agree closely, and the cap bounds the memory.
  const double res = std::clamp(std::sqrt(static_cast<double>(count) / 8.0), 16.0, 512.0);
  TriangleMesh tri = triangulate_surface(shape, static_cast<int>(res));
  std::vector<double> out = sample_mesh_uniform(tri, count, seed);
  out.insert(out.end(), tri.vertices.begin(), tri.vertices.end());
  project(shape, out);
  return out;
}

double shape_area(const ShapeParams& shape) { return surface_facts(normalized(shape)).area; }

}  // namespace lfsrecon::detail
