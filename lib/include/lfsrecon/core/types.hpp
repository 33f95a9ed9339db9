// Basic vocabulary shared by every stage: index type and a few constants.
#pragma once
#include <cstddef>
#include <cstdint>
#include <limits>

namespace lfsrecon {

/// Point index. 32 bits: inputs up to 4.29e9 points; halves the memory of every index array.
using index_t = std::uint32_t;

/// Marks "no point" in index arrays (for example a missing neighbour when k >= n).
inline constexpr index_t invalid_index = std::numeric_limits<index_t>::max();

}  // namespace lfsrecon
