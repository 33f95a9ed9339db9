// A cheap look at an input file's point count before reading it, so that a memory budget can refuse
// it up front: PLY and OFF from their headers (exact, non-finite points included), XYZ/TXT/PTS by
// counting lines and OBJ by counting `v` lines (upper bounds). Cost: O(header) for PLY/OFF, one
// sequential pass over the file for XYZ/OBJ (page-cache speed, no allocation per line).
// Thread-safety: reentrant.
#pragma once
#include <cstdint>
#include <optional>
#include <string>

namespace lfsrecon::cli {

/// Points the file at `path` announces or can at most hold; nullopt when the file cannot be opened
/// or its header is not understood (the reader will then give the precise error).
std::optional<std::uint64_t> peek_point_count(const std::string& path);

}  // namespace lfsrecon::cli
