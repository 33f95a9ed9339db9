// TEMPORARY placeholder for the analytic-shape side of evaluate_mesh until lib/src/sample lands:
// every entry point throws Error(invalid_argument). Replaced by analytic_reference.cpp.
#include "analytic_reference.hpp"

#include "lfsrecon/core/error.hpp"

namespace lfsrecon::detail {
namespace {
[[noreturn]] void unavailable() {
  throw Error(ErrorCode::invalid_argument, "evaluate_mesh: analytic references are not available in this build");
}
}  // namespace
std::vector<double> distances_to_shape(const ShapeParams&, const double*, std::size_t) { unavailable(); }
std::vector<double> sample_shape(const ShapeParams&, std::size_t, std::uint64_t) { unavailable(); }
double shape_area(const ShapeParams&) { unavailable(); }
}  // namespace lfsrecon::detail
