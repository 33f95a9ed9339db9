// Library version, for --version output and reports.
#pragma once
#include <string_view>

namespace lfsrecon {
std::string_view version() noexcept;
}  // namespace lfsrecon
