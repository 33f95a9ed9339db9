// Point counts from headers or line counts; see point_count.hpp.
#include "point_count.hpp"

#include <cstdio>
#include <memory>
#include <sstream>
#include <string_view>
#include <vector>

#include "lfsrecon/io/point_cloud_io.hpp"

namespace lfsrecon::cli {
namespace {

struct FileCloser {
  void operator()(std::FILE* f) const noexcept { std::fclose(f); }
};
using File = std::unique_ptr<std::FILE, FileCloser>;

// The first `limit` bytes of the file (headers are short; 64 KiB is far more than any PLY header).
std::string head(std::FILE* f, std::size_t limit) {
  std::string s(limit, '\0');
  s.resize(std::fread(s.data(), 1, limit, f));
  return s;
}

std::optional<std::uint64_t> ply_vertices(std::FILE* f) {
  const std::string h = head(f, 1 << 16);
  std::istringstream lines(h);
  std::string line;
  bool magic = false;
  std::optional<std::uint64_t> count;
  while (std::getline(lines, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (!magic) {
      if (line.find("ply") == std::string::npos) return std::nullopt;  // a BOM may precede it
      magic = true;
      continue;
    }
    std::istringstream words(line);
    std::string w, name;
    words >> w;
    if (w == "end_header") return count;
    if (w == "element") {
      std::uint64_t n = 0;
      if (words >> name >> n && name == "vertex") count = n;
    }
  }
  return std::nullopt;  // no end_header within the first 64 KiB
}

std::optional<std::uint64_t> off_vertices(std::FILE* f) {
  const std::string h = head(f, 1 << 16);
  std::istringstream lines(h);
  std::string line;
  bool keyword = false;
  while (std::getline(lines, line)) {
    if (const auto hash = line.find('#'); hash != std::string::npos) line.resize(hash);
    std::istringstream words(line);
    std::string w;
    if (!(words >> w)) continue;
    if (!keyword) {
      keyword = true;
      if (w.size() >= 3 && w.compare(w.size() - 3, 3, "OFF") == 0) {
        std::uint64_t n = 0;
        if (words >> n) return n;  // counts on the keyword line
        continue;
      }
    }
    std::istringstream counts(line);
    std::uint64_t n = 0;
    if (counts >> n) return n;
    return std::nullopt;
  }
  return std::nullopt;
}

// Lines (XYZ) or lines starting with "v " (OBJ), streamed through a fixed buffer.
std::uint64_t count_lines(std::FILE* f, bool obj_vertices_only) {
  std::vector<char> buf(1 << 20);
  std::uint64_t lines = 0;
  bool pending = false;  // XYZ: a last line without '\n'
  int state = 0;         // OBJ: 0 line start, 1 saw 'v', 2 rest of the line
  for (;;) {
    const std::size_t got = std::fread(buf.data(), 1, buf.size(), f);
    if (got == 0) break;
    for (std::size_t i = 0; i < got; ++i) {
      const char ch = buf[i];
      if (!obj_vertices_only) {
        if (ch == '\n') {
          ++lines;
          pending = false;
        } else {
          pending = true;
        }
        continue;
      }
      if (ch == '\n') {
        state = 0;
      } else if (state == 0) {
        state = ch == 'v' ? 1 : 2;
      } else if (state == 1) {
        if (ch == ' ' || ch == '\t') ++lines;
        state = 2;
      }
    }
  }
  return lines + (pending ? 1 : 0);
}

}  // namespace

std::optional<std::uint64_t> peek_point_count(const std::string& path) {
  PointCloudFormat format{};
  try {
    format = format_from_path(path);
  } catch (const std::exception&) {
    return std::nullopt;
  }
  const File f(std::fopen(path.c_str(), "rb"));
  if (!f) return std::nullopt;
  switch (format) {
    case PointCloudFormat::ply: return ply_vertices(f.get());
    case PointCloudFormat::off: return off_vertices(f.get());
    case PointCloudFormat::xyz: return count_lines(f.get(), false);
    case PointCloudFormat::obj: return count_lines(f.get(), true);
  }
  return std::nullopt;
}

}  // namespace lfsrecon::cli
