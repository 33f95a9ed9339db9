// Internal helpers shared by the readers and writers: whole-file reading, error formatting, number
// parsing with std::from_chars, line/token scanning with line numbers, and a point accumulator.
// Everything here is O(input) and reentrant; nothing allocates per point except amortised growth.
#pragma once
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"

namespace lfsrecon::detail {

/// The bytes of a whole file, read with one read() into an uninitialised buffer.
struct FileBytes {
  std::unique_ptr<char[]> data;
  std::size_t size = 0;
  [[nodiscard]] std::string_view view() const noexcept { return {data.get(), size}; }
};

/// Throws Error(io) naming the path when it cannot be opened or read, or is a directory.
FileBytes read_file_bytes(const std::string& path);

[[noreturn]] inline void fail(ErrorCode code, const std::string& message) { throw Error(code, message); }

/// A token as shown in messages: at most 40 characters, control bytes replaced by '?'.
inline std::string shown(std::string_view token) {
  std::string s;
  const std::size_t n = token.size() < 40 ? token.size() : 40;
  s.reserve(n + 3);
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(token[i]);
    s += (c < 0x20 || c >= 0x7f) ? '?' : static_cast<char>(c);
  }
  if (token.size() > n) s += "...";
  return s;
}

/// A token in single quotes, for messages. (Built by appending: GCC 12 warns falsely on "'" + string&&.)
inline std::string quoted(std::string_view token) {
  std::string s(1, '\'');
  s += shown(token);
  s += '\'';
  return s;
}

inline std::string found_text(std::string_view token, bool at_end) {
  return at_end ? std::string("end of file") : quoted(token);
}

/// Skips a UTF-8 byte-order mark (written by some Windows tools in front of text files).
inline std::string_view strip_bom(std::string_view s) {
  if (s.size() >= 3 && static_cast<unsigned char>(s[0]) == 0xEF && static_cast<unsigned char>(s[1]) == 0xBB &&
      static_cast<unsigned char>(s[2]) == 0xBF)
    s.remove_prefix(3);
  return s;
}

// std::from_chars reports out-of-range for magnitudes beyond double: treat them like strtod does
// (±inf or ±0) so 1e999 is a non-finite point, not a parse error. Rare path: may allocate.
inline bool parse_double_out_of_range(const char* b, const char* e, double& out) {
  const std::string copy(b, e);
  char* stop = nullptr;
  out = std::strtod(copy.c_str(), &stop);
  return stop == copy.c_str() + copy.size();
}

/// Parses the whole token as a double (optional leading '+', nan/inf accepted). False if malformed.
inline bool parse_double(const char* b, const char* e, double& out) {
  if (b < e && *b == '+') ++b;
  if (b >= e || *b == '+') return false;
  const auto [ptr, ec] = std::from_chars(b, e, out);
  if (ptr != e) return false;
  if (ec == std::errc::result_out_of_range) return parse_double_out_of_range(b, e, out);
  return ec == std::errc();
}
inline bool parse_double(std::string_view t, double& out) { return parse_double(t.data(), t.data() + t.size(), out); }

inline bool parse_i64(std::string_view t, std::int64_t& out) {
  const char* b = t.data();
  const char* e = b + t.size();
  if (b < e && *b == '+') ++b;
  if (b >= e || *b == '+') return false;
  const auto [ptr, ec] = std::from_chars(b, e, out);
  return ptr == e && ec == std::errc();
}

inline bool parse_u64(std::string_view t, std::uint64_t& out) {
  const char* b = t.data();
  const char* e = b + t.size();
  if (b < e && *b == '+') ++b;
  if (b >= e || *b == '+' || *b == '-') return false;
  const auto [ptr, ec] = std::from_chars(b, e, out);
  return ptr == e && ec == std::errc();
}

inline bool is_blank(char c) noexcept { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }

/// Iterates over the lines of a text (LF or CRLF), counting line numbers from 1.
struct LineReader {
  const char* p;
  const char* end;
  std::uint64_t line = 0;

  explicit LineReader(std::string_view text) : p(text.data()), end(text.data() + text.size()) {}

  bool next(std::string_view& out) {
    if (p >= end) return false;
    ++line;
    const auto* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<std::size_t>(end - p)));
    const char* stop = nl ? nl : end;
    const char* e = stop;
    if (e > p && e[-1] == '\r') --e;
    out = std::string_view(p, static_cast<std::size_t>(e - p));
    p = nl ? nl + 1 : end;
    return true;
  }
  [[nodiscard]] std::size_t remaining() const noexcept { return static_cast<std::size_t>(end - p); }
};

/// Splits one line into blank-separated tokens; `extra_sep` (e.g. ',') is also a separator.
struct Tokens {
  std::string_view rest;
  char extra_sep = ' ';

  bool sep(char c) const noexcept { return is_blank(c) || c == extra_sep; }
  bool next(std::string_view& tok) {
    std::size_t i = 0;
    while (i < rest.size() && sep(rest[i])) ++i;
    if (i == rest.size()) { rest = {}; return false; }
    std::size_t j = i;
    while (j < rest.size() && !sep(rest[j])) ++j;
    tok = rest.substr(i, j - i);
    rest.remove_prefix(j);
    return true;
  }
  [[nodiscard]] bool empty() {
    std::string_view copy = rest;
    std::string_view t;
    Tokens probe{copy, extra_sep};
    return !probe.next(t);
  }
};

/// Removes a '#' comment from a line.
inline std::string_view strip_comment(std::string_view line) {
  const auto h = line.find('#');
  return h == std::string_view::npos ? line : line.substr(0, h);
}

/// Collects finite points in file order; points with a NaN/Inf coordinate only leave their index.
struct CloudBuilder {
  ReadResult result;
  bool with_normals = false;

  void add(std::uint64_t element, double x, double y, double z) {
    if (!(std::isfinite(x) && std::isfinite(y) && std::isfinite(z))) {
      result.non_finite.push_back(element);
      return;
    }
    result.cloud.xyz.insert(result.cloud.xyz.end(), {x, y, z});
    result.source_index.push_back(element);
  }
  void add(std::uint64_t element, const double* xyz, const double* n) {
    if (!(std::isfinite(xyz[0]) && std::isfinite(xyz[1]) && std::isfinite(xyz[2]))) {
      result.non_finite.push_back(element);
      return;
    }
    result.cloud.xyz.insert(result.cloud.xyz.end(), {xyz[0], xyz[1], xyz[2]});
    result.source_index.push_back(element);
    if (with_normals)
      result.cloud.normals.insert(result.cloud.normals.end(),
                                  {static_cast<float>(n[0]), static_cast<float>(n[1]), static_cast<float>(n[2])});
  }
};

/// Checks ReadOptions::max_points and the 32-bit index limit for an announced or running count.
inline void check_point_limit(const std::string& name, std::uint64_t count, const ReadOptions& options) {
  if (options.max_points != 0 && count > options.max_points)
    fail(ErrorCode::resource, name + ": " + std::to_string(count) + " points exceed the limit of " +
                                  std::to_string(options.max_points) + " (ReadOptions::max_points)");
  if (count > 0xFFFFFFFFull)
    fail(ErrorCode::resource, name + ": " + std::to_string(count) + " points exceed the supported 4294967295");
}

// Format-specific readers (ply_reader.cpp, text_readers.cpp).
ReadResult read_ply_points(std::string_view bytes, const std::string& name, const ReadOptions& options);
/// read_ply_points on a file; large binary files with a plain vertex layout are streamed.
ReadResult read_ply_file(const std::string& path, const ReadOptions& options);
ReadResult read_xyz_points(std::string_view bytes, const std::string& name, const ReadOptions& options);
ReadResult read_off_points(std::string_view bytes, const std::string& name, const ReadOptions& options);
ReadResult read_obj_points(std::string_view bytes, const std::string& name, const ReadOptions& options);
TriangleMesh read_ply_mesh(std::string_view bytes, const std::string& name, const ReadOptions& options);
TriangleMesh read_off_mesh(std::string_view bytes, const std::string& name, const ReadOptions& options);
TriangleMesh read_obj_mesh(std::string_view bytes, const std::string& name, const ReadOptions& options);

/// Fan-triangulates one polygon (already validated indices) into `tris`.
inline void fan_triangulate(const std::vector<index_t>& poly, std::vector<index_t>& tris) {
  for (std::size_t i = 2; i < poly.size(); ++i) tris.insert(tris.end(), {poly[0], poly[i - 1], poly[i]});
}

}  // namespace lfsrecon::detail
