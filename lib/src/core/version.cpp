#include "lfsrecon/core/version.hpp"

namespace lfsrecon {
std::string_view version() noexcept { return "0.1.0"; }
}  // namespace lfsrecon
