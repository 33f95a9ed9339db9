// Internal to lib/src/eval: the analytic-shape side of evaluate_mesh (distances through
// closest_point, dense projected samples of the shape). Kept apart so the mesh-only parts of the
// evaluator do not depend on the samplers.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "lfsrecon/sample/surface.hpp"

namespace lfsrecon::detail {

/// |x - closest_point(shape, x)| for each of the n interleaved points (parallel).
std::vector<double> distances_to_shape(const ShapeParams& shape, const double* xyz, std::size_t n);

/// About `count` points on the shape: area-uniform samples of a fine triangulation of the shape
/// plus its vertices, all projected onto the shape by closest_point. Interleaved xyz.
std::vector<double> sample_shape(const ShapeParams& shape, std::size_t count, std::uint64_t seed);

/// Area of the shape (surface_facts).
double shape_area(const ShapeParams& shape);

}  // namespace lfsrecon::detail
