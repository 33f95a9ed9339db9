// The truth JSON written by `lfsrecon sample --truth` and read by `lfsrecon eval --truth`:
// {"shape": name, "a","b","c": parameters, "euler_characteristic", "boundary_loops", "components",
//  "orientable", "area", "points", "spacing", "poisson_radius", "sampling", "seed", "noise", "outliers"}.
#pragma once
#include <string>

#include "lfsrecon/sample/surface_sample.hpp"

namespace lfsrecon::cli {

void write_truth_file(const std::string& path, const SurfaceSample& s, const std::string& sampling, std::uint64_t seed,
                      double noise, double outliers);

/// Reads the shape back; throws Error(parse) naming the file and the missing or bad key.
ShapeParams read_truth_shape(const std::string& path);

}  // namespace lfsrecon::cli
